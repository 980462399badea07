# Cutlery scattered in front of a UR3 mounted at the near edge of the table.
name: cutlery_ur3
seed: 1
robots:
  - kind: ur3
    base_xyz: [0.0, -0.42, 0.75]
    base_yaw_deg: 90
objects:
  - {label: fork, xy: [-0.15, -0.15], yaw_deg: 30}
  - {label: knife, xy: [0.06, -0.12], yaw_deg: 120}
  - {label: spoon, xy: [0.18, -0.24], yaw_deg: 250}
  - {label: fork, xy: [-0.05, -0.21], yaw_deg: 80}
camera:
  noise: kinect  # what a structured-light RGB-D camera reports (rearrange_drake/sensor_noise.py)
