"""Online gap tracking for high-power laser butt welding (ROS 2 Jazzy).

Data flow, module by module::

    camera (render / replay)  ->  measurement  ->  estimation (PF + BP)
        ->  command  ->  servo

The cores (everything outside ``gap_tracking.nodes`` and
``gap_tracking.launch``) never import rclpy.
"""

__version__ = "0.1.0"
