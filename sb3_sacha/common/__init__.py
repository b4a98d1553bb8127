"""Building blocks shared by the algorithms: network layers and the multi-agent replay buffer."""
