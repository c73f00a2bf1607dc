"""The ROS 2 nodes: thin adapters over the cores (one node per file, each with main())."""
