# A mixed table shared by a UR3 (near edge) and a TIAGo (far edge).
name: mixed_two_arms
seed: 3
robots:
  - kind: ur3
    base_xyz: [0.0, -0.42, 0.75]
    base_yaw_deg: 90
  - kind: tiago
    base_xyz: [0.0, 0.62, 0.0]
    base_yaw_deg: -90
objects:
  - {label: fork, xy: [-0.20, -0.20], yaw_deg: 45}
  - {label: knife, xy: [0.15, -0.15], yaw_deg: 160}
  - {label: scissors, xy: [0.12, -0.27], yaw_deg: 10}
  - {label: apple, xy: [-0.25, 0.15], yaw_deg: 0}
  - {label: cell phone, xy: [0.20, 0.15], yaw_deg: 30}
  - {label: book, xy: [0.00, 0.05], yaw_deg: 80}
camera:
  noise: kinect  # what a structured-light RGB-D camera reports (rearrange_drake/sensor_noise.py)
