"""Force-space environments: the batched FLEX env (force_space), its gymnasium faces (gym) and rsl-rl adapter."""
