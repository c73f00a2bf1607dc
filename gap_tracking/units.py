"""Units: SI (metres, seconds) on the wire and in bags, millimetres in the cores.

Stamps are integer nanoseconds; a ROS message carries metres.
"""

NS = 1_000_000_000  # nanoseconds per second
MM = 1e-3  # metres per millimetre
