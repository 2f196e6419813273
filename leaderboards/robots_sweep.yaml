# The robot grid behind the robot leaderboards (`make leaderboard-robots`; its budget is in leaderboards/README.md).
# FLEX (td3, axis frame) trained in force space under matched physics on each backend (3 seeds x 2 joint types = 18
# training runs, each shared by every cell that executes it), executed with grasping by Panda, UR5e and Kinova3;
# the random, constant and analytic baselines through the same robots; the 13 bundled test objects, one trial per
# object, trained policy or baseline seed, and profile.
out: ../runs/leaderboard_robots
cells:
  # The transfer cube (its diagonal is Table II under matched): trained on A, executed on every B by every robot.
  - method: td3
    train_backend: [mujoco, sapien, pybullet]
    eval_backends: [mujoco, sapien, pybullet]
    robot: [panda, ur5e, kinova3]
    joint: [prismatic, revolute]
    profile: matched
    seed: [0, 1, 2]
    trials: 1
  # Table II under the randomized and native profiles: the same matched-trained policies on their own backend.
  - &own_backend
    method: td3
    train_backend: mujoco
    eval_backends: [mujoco]
    robot: [panda, ur5e, kinova3]
    joint: [prismatic, revolute]
    profile: [randomized, native]
    train_profile: matched
    seed: [0, 1, 2]
    trials: 1
  - {<<: *own_backend, train_backend: sapien, eval_backends: [sapien]}
  - {<<: *own_backend, train_backend: pybullet, eval_backends: [pybullet]}
  # The baselines in every table: each robot on every backend under every profile (seed: the evaluation seed).
  - method: [random, constant, analytic]
    eval_backends: [mujoco, sapien, pybullet]
    robot: [panda, ur5e, kinova3]
    joint: [prismatic, revolute]
    profile: [matched, randomized, native]
    seed: 0
    trials: 1
