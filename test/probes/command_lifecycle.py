"""A lifecycle manager driving the command node through its states, commands counted in
each."""

import json
import time

import rclpy
from geometry_msgs.msg import PointStamped, TwistStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from std_srvs.srv import SetBool

from probe_lib import await_ready, wait_for_command_node

rclpy.init()
node = rclpy.create_node("lifecycle_probe")  # a lifecycle manager, as nav2's would be
twists = []
node.create_subscription(TwistStamped, "/welding_head/cmd_twist",
                         lambda m: twists.append(m.twist.linear.y), 5000)
pub = node.create_publisher(PointStamped, "/gap/path_position", 5000)
change = node.create_client(ChangeState, "/offset_command/change_state")
get = node.create_client(GetState, "/offset_command/get_state")
enable = node.create_client(SetBool, "/offset_command/enable")
wait_for_command_node(node, pub, change, get, enable, active=False)  # it starts unconfigured


def call(client, request):
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    return future.result()


def state():
    return call(get, GetState.Request()).current_state.label


def transition(tid):
    return call(change, ChangeState.Request(transition=Transition(id=tid))).success


k = [0]


def feed(n):  # the gap 0.3 mm away; frames 1 ms apart in frame time
    for _ in range(n):
        msg = PointStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10**9 + k[0] * 10**6, 10**9)
        msg.point.y = 0.3e-3
        pub.publish(msg)
        k[0] += 1
        rclpy.spin_once(node, timeout_sec=0.0005)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)


log = {"start": state()}
feed(100)
log["unconfigured_cmds"] = len(twists)
log["configure"] = transition(Transition.TRANSITION_CONFIGURE)
log["after_configure"] = state()
feed(100)
log["inactive_cmds"] = len(twists)
log["activate"] = transition(Transition.TRANSITION_ACTIVATE)
log["after_activate"] = state()
await_ready(node, ["offset_command"], pub)  # active: its link matched at both ends
feed(200)
log["active_cmds"] = len(twists) - log["inactive_cmds"]
log["max_active_mm_s"] = max(abs(v) for v in twists) * 1e3 if twists else 0.0
n = len(twists)
log["deactivate"] = transition(Transition.TRANSITION_DEACTIVATE)
log["after_deactivate"] = state()
end = time.monotonic() + 0.3
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.02)
log["deactivation_cmds"] = twists[n:]
n = len(twists)
feed(100)
log["deactivated_cmds"] = len(twists) - n
log["enable"] = call(enable, SetBool.Request(data=True)).success
log["after_enable"] = state()
n = len(twists)
feed(100)
log["enabled_cmds"] = len(twists) - n
print(json.dumps(log), flush=True)
node.destroy_node()
rclpy.try_shutdown()
