"""A cell's tool waiting for the tracker's nodes and endpoints under /cell9."""

import time

import rclpy

rclpy.init()
node = rclpy.create_node("cell_tool")
want = {("gap_measurement", "/cell9"), ("gap_estimator", "/cell9"),
        ("offset_command", "/cell9")}


def state():
    return (int(want <= set(node.get_node_names_and_namespaces())),
            node.count_subscribers("/cell9/camera/ir/image_raw"),
            node.count_publishers("/cell9/welding_head/cmd_offset"))


end = time.monotonic() + 60
while min(state()) < 1 and time.monotonic() < end:  # nodes, then their endpoints
    rclpy.spin_once(node, timeout_sec=0.1)
print(*state(), flush=True)
