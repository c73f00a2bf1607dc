"""What the nodes of this package share, one concern a module.

- ``qos``: every topic's QoS profile, and why;
- ``params``: config sections as declared parameters;
- ``diagnostics``: a node's /diagnostics status and rate-limited log lines;
- ``head``: the welding head's position as a node hears it;
- ``frame_age``: skipping live inputs too old to act on;
- ``local_bus``: delivery between the nodes of one process;
- ``readiness``: DDS matches counted before the replay starts;
- ``lifecycle``: the managed tracker nodes' transitions;
- ``middleware``: the executor, and the Fast DDS profile a node process starts with;
- ``process``: a node process, from start to drain and exit code;
- ``report``: each node's end-of-run figures, written for the launcher.
"""
