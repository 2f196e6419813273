# PartNet-Mobility sample 7179 (an oven; ../shared/partnet-mobility-samples/7179, outside the repository): its
# bottom-hinged door and its tray (which has no handle mesh), a split each, so that a policy of that joint type runs
# on it alone. Scale 0.3, as the paper's revolute objects.
name: samples_7179
root: ../../shared/partnet-mobility-samples
description: PartNet-Mobility sample 7179, its door (split door) and its tray (split tray).
splits:
  door:
    - {id: 7179, category: oven, joint_type: revolute, scale: 0.3, link: link_3}
  tray:
    - {id: 7179, category: oven, joint_type: prismatic, scale: 0.3, link: link_0}
