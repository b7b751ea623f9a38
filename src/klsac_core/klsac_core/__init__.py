"""KLSAC learning core: ALD kernel features, LS2BR critic, SAC actor (pure numpy/torch, no ROS)."""
