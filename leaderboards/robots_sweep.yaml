# The robot grid behind the robot leaderboards (`make leaderboard-robots`; its cost is in leaderboards/README.md):
# a FLEX policy (td3, axis frame) trained in force space on each backend, then executed by each robot (grasp mode)
# on every backend, beside the random, constant and analytic baselines (evaluated only: one cell per robot, joint
# and seed, whatever train_backend says), on the 13 bundled test objects, under the matched, randomized and
# native profiles.
out: ../runs/leaderboard_robots
cells:
  method: [td3, random, constant, analytic]
  train_backend: [mujoco, sapien, pybullet]
  eval_backends: [mujoco, sapien, pybullet]
  robot: [panda, ur5e, kinova3]
  joint: [prismatic, revolute]
  profile: [matched, randomized, native]
  seed: [0, 1, 2]
  trials: 10
