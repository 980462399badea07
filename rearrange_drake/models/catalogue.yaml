# The object catalogue: one entry per class, named as in COCO.
#
# Object frame: origin at the centre of the footprint's bounding box, on the table surface;
# +x points along the long side towards the object's functional end (tines, blade, bowl, nose,
# top), so the object's yaw is the angle of its +x axis in the world.
# Parts are primitive shapes in that frame (xyz is the part's centre, size in metres):
#   box [lx, ly, lz]; cylinder [radius, length] (axis z); ellipsoid [a, b, c].
# role: body | handle (a differently coloured grip, used for handle detection) | feature.
# collision: false keeps a part visual only; `collision_shapes` replaces the visual parts'
# collision geometry (fruit collide as flat-bottomed cylinders so that they do not roll).
# category: groups that a tidy layout keeps together (cutlery, fruit, desk, ...).
# symmetry: none | "180" | full -- used when measuring yaw errors.
# grasp: where the gripper closes, in the object frame: xy (m), yaw offset of the closing
# direction relative to the object's y axis (rad), height above the table (m) and the width
# across the jaws (m).
#
# tools/generate_models.py turns this file into objects/<class>.sdf; tests check they agree.

fork:
  category: cutlery
  mass: 0.05
  symmetry: none
  has_handle: true
  grasp: {xy: [-0.025, 0.0], height: 0.006, width: 0.020}
  collision_shapes:
    - {shape: box, size: [0.100, 0.020, 0.012], xyz: [-0.045, 0.0, 0.006]}
    - {shape: box, size: [0.090, 0.024, 0.005], xyz: [0.050, 0.0, 0.0025]}
  parts:
    - {role: handle, shape: box, size: [0.100, 0.020, 0.012], xyz: [-0.045, 0.0, 0.006], rgba: [0.30, 0.16, 0.08, 1]}
    - {role: body, shape: box, size: [0.030, 0.012, 0.006], xyz: [0.020, 0.0, 0.003], rgba: [0.78, 0.78, 0.82, 1]}
    - {role: body, shape: box, size: [0.025, 0.026, 0.005], xyz: [0.0475, 0.0, 0.0025], rgba: [0.78, 0.78, 0.82, 1]}
    - {role: feature, shape: box, size: [0.035, 0.004, 0.004], xyz: [0.0775, 0.0105, 0.002], rgba: [0.78, 0.78, 0.82, 1]}
    - {role: feature, shape: box, size: [0.035, 0.004, 0.004], xyz: [0.0775, 0.0035, 0.002], rgba: [0.78, 0.78, 0.82, 1]}
    - {role: feature, shape: box, size: [0.035, 0.004, 0.004], xyz: [0.0775, -0.0035, 0.002], rgba: [0.78, 0.78, 0.82, 1]}
    - {role: feature, shape: box, size: [0.035, 0.004, 0.004], xyz: [0.0775, -0.0105, 0.002], rgba: [0.78, 0.78, 0.82, 1]}

knife:
  category: cutlery
  mass: 0.06
  symmetry: none
  has_handle: true
  grasp: {xy: [-0.030, 0.0], height: 0.006, width: 0.020}
  parts:
    - {role: handle, shape: box, size: [0.100, 0.020, 0.012], xyz: [-0.055, 0.0, 0.006], rgba: [0.10, 0.10, 0.12, 1]}
    - {role: body, shape: box, size: [0.110, 0.022, 0.004], xyz: [0.050, 0.0, 0.002], rgba: [0.80, 0.80, 0.84, 1]}

spoon:
  category: cutlery
  mass: 0.05
  symmetry: none
  has_handle: true
  grasp: {xy: [-0.008, 0.0], height: 0.006, width: 0.018}
  parts:
    - {role: handle, shape: box, size: [0.100, 0.018, 0.012], xyz: [-0.035, 0.0, 0.006], rgba: [0.10, 0.35, 0.70, 1]}
    - {role: body, shape: box, size: [0.026, 0.010, 0.006], xyz: [0.028, 0.0, 0.003], rgba: [0.78, 0.78, 0.82, 1]}
    - {role: body, shape: cylinder, size: [0.022, 0.008], xyz: [0.063, 0.0, 0.004], rgba: [0.78, 0.78, 0.82, 1]}

scissors:
  category: tools
  mass: 0.08
  symmetry: none
  has_handle: true
  grasp: {xy: [-0.040, 0.0], height: 0.006, width: 0.050}
  collision_shapes:
    - {shape: box, size: [0.060, 0.050, 0.010], xyz: [-0.055, 0.0, 0.005]}
    - {shape: box, size: [0.110, 0.016, 0.006], xyz: [0.030, 0.0, 0.003]}
  parts:
    - {role: handle, shape: box, size: [0.060, 0.022, 0.010], xyz: [-0.055, 0.014, 0.005], rgba: [0.95, 0.45, 0.05, 1]}
    - {role: handle, shape: box, size: [0.060, 0.022, 0.010], xyz: [-0.055, -0.014, 0.005], rgba: [0.95, 0.45, 0.05, 1]}
    - {role: body, shape: box, size: [0.110, 0.016, 0.006], xyz: [0.030, 0.0, 0.003], rgba: [0.75, 0.75, 0.78, 1]}
    - {role: feature, shape: cylinder, size: [0.008, 0.008], xyz: [-0.020, 0.0, 0.004], rgba: [0.40, 0.40, 0.42, 1]}

apple:
  category: fruit
  mass: 0.18
  symmetry: full
  has_handle: false
  grasp: {xy: [0.0, 0.0], height: 0.035, width: 0.072}
  collision_shapes:
    - {shape: cylinder, size: [0.036, 0.070], xyz: [0.0, 0.0, 0.035]}
  parts:
    - {role: body, shape: ellipsoid, size: [0.038, 0.038, 0.036], xyz: [0.0, 0.0, 0.036], rgba: [0.80, 0.08, 0.08, 1]}
    - {role: feature, shape: cylinder, size: [0.003, 0.012], xyz: [0.0, 0.0, 0.074], rgba: [0.35, 0.20, 0.05, 1]}

orange:
  category: fruit
  mass: 0.15
  symmetry: full
  has_handle: false
  grasp: {xy: [0.0, 0.0], height: 0.034, width: 0.070}
  collision_shapes:
    - {shape: cylinder, size: [0.035, 0.068], xyz: [0.0, 0.0, 0.034]}
  parts:
    - {role: body, shape: ellipsoid, size: [0.037, 0.037, 0.035], xyz: [0.0, 0.0, 0.035], rgba: [1.00, 0.55, 0.00, 1]}

banana:
  category: fruit
  mass: 0.12
  symmetry: none
  has_handle: false
  grasp: {xy: [-0.008, -0.004], height: 0.015, width: 0.034}
  parts:
    - {role: body, shape: box, size: [0.080, 0.034, 0.030], xyz: [-0.008, -0.004, 0.015], rgba: [0.98, 0.85, 0.15, 1]}
    - {role: body, shape: box, size: [0.050, 0.030, 0.026], xyz: [-0.068, 0.006, 0.013], yaw: 0.35, rgba: [0.98, 0.85, 0.15, 1]}
    - {role: body, shape: box, size: [0.050, 0.030, 0.026], xyz: [0.052, 0.006, 0.013], yaw: -0.35, rgba: [0.98, 0.85, 0.15, 1]}
    - {role: feature, shape: box, size: [0.020, 0.012, 0.012], xyz: [0.085, 0.017, 0.012], yaw: -0.35, rgba: [0.40, 0.28, 0.08, 1]}

cup:
  category: tableware
  mass: 0.20
  symmetry: none
  has_handle: false
  grasp: {xy: [-0.0125, 0.0], height: 0.060, width: 0.070}
  parts:
    - {role: body, shape: cylinder, size: [0.035, 0.090], xyz: [-0.0125, 0.0, 0.045], rgba: [0.92, 0.92, 0.96, 1]}
    - {role: feature, shape: box, size: [0.026, 0.010, 0.050], xyz: [0.0345, 0.0, 0.045], rgba: [0.92, 0.92, 0.96, 1]}

mouse:
  category: desk
  mass: 0.09
  symmetry: none
  has_handle: false
  grasp: {xy: [-0.015, 0.0], height: 0.018, width: 0.060}
  parts:
    - {role: body, shape: box, size: [0.080, 0.060, 0.032], xyz: [-0.015, 0.0, 0.016], rgba: [0.45, 0.45, 0.50, 1]}
    - {role: body, shape: box, size: [0.030, 0.044, 0.026], xyz: [0.040, 0.0, 0.013], rgba: [0.45, 0.45, 0.50, 1]}
    - {role: feature, shape: box, size: [0.012, 0.004, 0.004], xyz: [0.040, 0.0, 0.028], rgba: [0.10, 0.10, 0.10, 1]}

remote:
  category: desk
  mass: 0.12
  symmetry: none
  has_handle: false
  grasp: {xy: [-0.010, 0.0], height: 0.012, width: 0.045}
  parts:
    - {role: body, shape: box, size: [0.140, 0.045, 0.020], xyz: [-0.015, 0.0, 0.010], rgba: [0.12, 0.12, 0.14, 1]}
    - {role: body, shape: box, size: [0.030, 0.034, 0.018], xyz: [0.070, 0.0, 0.009], rgba: [0.12, 0.12, 0.14, 1]}
    - {role: feature, shape: cylinder, size: [0.006, 0.004], xyz: [0.065, 0.0, 0.020], rgba: [0.90, 0.10, 0.10, 1]}

cell phone:
  category: desk
  mass: 0.17
  symmetry: "180"
  has_handle: false
  grasp: {xy: [0.0, 0.0], height: 0.006, width: 0.070}
  parts:
    - {role: body, shape: box, size: [0.150, 0.070, 0.010], xyz: [0.0, 0.0, 0.005], rgba: [0.15, 0.15, 0.18, 1]}
    - {role: feature, shape: box, size: [0.130, 0.062, 0.001], xyz: [0.0, 0.0, 0.0105], collision: false, rgba: [0.10, 0.20, 0.35, 1]}

book:
  category: desk
  mass: 0.25
  symmetry: "180"
  has_handle: false
  grasp: {xy: [0.0, 0.0], height: 0.012, width: 0.075}
  parts:
    - {role: body, shape: box, size: [0.150, 0.075, 0.022], xyz: [0.0, 0.0, 0.011], rgba: [0.55, 0.10, 0.15, 1]}
