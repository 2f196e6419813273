"""Learning: TD3 with the two-headed actor, PPO through rsl-rl-lib, the yaw curriculum, policies and run folders."""
