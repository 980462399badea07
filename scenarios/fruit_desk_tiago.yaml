# Fruit and desk items in front of a TIAGo whose base stands under the far edge of the table.
name: fruit_desk_tiago
seed: 2
robots:
  - kind: tiago
    base_xyz: [0.0, 0.62, 0.0]
    base_yaw_deg: -90
objects:
  - {label: apple, xy: [-0.20, 0.10], yaw_deg: 0}
  - {label: orange, xy: [0.00, 0.15], yaw_deg: 0}
  - {label: banana, xy: [0.20, 0.04], yaw_deg: 20}
  - {label: mouse, xy: [-0.10, -0.03], yaw_deg: 200}
  - {label: remote, xy: [0.17, 0.22], yaw_deg: 100}
  - {label: cup, xy: [-0.30, 0.25], yaw_deg: 60}
camera:
  noise: kinect  # what a structured-light RGB-D camera reports (rearrange_drake/sensor_noise.py)
