# The object catalog of icub-sim: 10 training and 5 novel everyday objects, like the thesis' Figure 7.1.
# size: m, extents of the bounding box x, y, z at yaw 0 (cylinder/sphere: diameter, diameter, height).
# mesh: OBJ/STL relative to this file, scaled to size (meshes/*.obj come from make_meshes.py).
# The physics uses a mesh's convex hull, so a cup is grasped as the solid it looks like from outside.
objects:
  - {name: soup_can,      set: training, shape: cylinder, size: [0.066, 0.066, 0.102], mesh: null, mass: 0.30, friction: 0.9, color: [0.80, 0.20, 0.20]}
  - {name: juice_box,     set: training, shape: box,      size: [0.045, 0.065, 0.105], mesh: null, mass: 0.22, friction: 0.8, color: [0.95, 0.60, 0.10]}
  - {name: tennis_ball,   set: training, shape: sphere,   size: [0.066, 0.066, 0.066], mesh: null, mass: 0.06, friction: 1.0, color: [0.80, 0.90, 0.20]}
  - {name: water_bottle,  set: training, shape: mesh,     size: [0.062, 0.062, 0.135], mesh: meshes/bottle.obj, mass: 0.20, friction: 0.8, color: [0.40, 0.70, 0.95]}
  - {name: cup,           set: training, shape: mesh,     size: [0.072, 0.072, 0.090], mesh: meshes/cup.obj, mass: 0.15, friction: 0.8, color: [0.95, 0.95, 0.90]}
  - {name: tea_box,       set: training, shape: box,      size: [0.070, 0.070, 0.070], mesh: null, mass: 0.12, friction: 0.8, color: [0.20, 0.60, 0.30]}
  - {name: spray_can,     set: training, shape: cylinder, size: [0.050, 0.050, 0.130], mesh: null, mass: 0.25, friction: 0.8, color: [0.60, 0.60, 0.70]}
  - {name: toy_block,     set: training, shape: box,      size: [0.050, 0.050, 0.080], mesh: null, mass: 0.06, friction: 0.9, color: [0.20, 0.30, 0.90]}
  - {name: pill_bottle,   set: training, shape: capsule,  size: [0.045, 0.045, 0.100], mesh: null, mass: 0.08, friction: 0.9, color: [0.90, 0.50, 0.10]}
  - {name: yogurt_pot,    set: training, shape: mesh,     size: [0.075, 0.075, 0.080], mesh: meshes/yogurt_pot.obj, mass: 0.14, friction: 0.8, color: [0.95, 0.85, 0.85]}
  - {name: coffee_can,    set: novel,    shape: cylinder, size: [0.076, 0.076, 0.120], mesh: null, mass: 0.35, friction: 0.9, color: [0.35, 0.20, 0.10]}
  - {name: orange,        set: novel,    shape: sphere,   size: [0.074, 0.074, 0.074], mesh: null, mass: 0.15, friction: 1.0, color: [1.00, 0.55, 0.00]}
  - {name: cracker_box,   set: novel,    shape: box,      size: [0.055, 0.080, 0.125], mesh: null, mass: 0.25, friction: 0.8, color: [0.85, 0.75, 0.30]}
  - {name: shampoo,       set: novel,    shape: mesh,     size: [0.058, 0.058, 0.130], mesh: meshes/shampoo.obj, mass: 0.22, friction: 0.8, color: [0.60, 0.30, 0.80]}
  - {name: small_cup,     set: novel,    shape: mesh,     size: [0.060, 0.060, 0.070], mesh: meshes/cup.obj, mass: 0.10, friction: 0.8, color: [0.30, 0.80, 0.80]}
