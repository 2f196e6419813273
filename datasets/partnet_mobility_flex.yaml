# The FLEX paper's real PartNet-Mobility objects (DESIGN.md section 3). The dataset cannot be bundled (it needs
# a registered account): root is null, so pass --partnet-root DIR (a folder holding the <id>/ folders).
# Test ids are the paper's. Training: microwave 7265 is the paper's; the paper names no dishwasher or drawer
# id, so dishwasher 11700 and drawer cabinet 45841 are flexbench's picks (see datasets/README.md).
# Joint types follow Table I and the authors' code; scales follow the code (0.4 prismatic, 0.3 revolute).
# No link is given: the loader picks the target by joint type (the largest-travel drawer or door).
name: partnet_mobility_flex
root: null
description: The FLEX paper's PartNet-Mobility split (train 3, test 13); requires --partnet-root.
splits:
  train:
    - {id: 45841, category: cabinet, joint_type: prismatic, scale: 0.4}
    - {id: 7265, category: microwave, joint_type: revolute, scale: 0.3}
    - {id: 11700, category: dishwasher, joint_type: revolute, scale: 0.3}
  test:
    - {id: 44853, category: cabinet, joint_type: prismatic, scale: 0.4}
    - {id: 45132, category: cabinet, joint_type: prismatic, scale: 0.4}
    - {id: 45162, category: cabinet, joint_type: prismatic, scale: 0.4}
    - {id: 103013, category: trashcan, joint_type: prismatic, scale: 0.4}
    - {id: 12231, category: trashcan, joint_type: prismatic, scale: 0.4}
    - {id: 102996, category: trashcan, joint_type: prismatic, scale: 0.4}
    - {id: 7310, category: microwave, joint_type: revolute, scale: 0.3}
    - {id: 7167, category: microwave, joint_type: revolute, scale: 0.3}
    - {id: 7263, category: microwave, joint_type: revolute, scale: 0.3}
    - {id: 7128, category: microwave, joint_type: revolute, scale: 0.3}
    - {id: 12606, category: dishwasher, joint_type: revolute, scale: 0.3}
    - {id: 12092, category: dishwasher, joint_type: revolute, scale: 0.3}
    - {id: 12558, category: dishwasher, joint_type: revolute, scale: 0.3}
