# Pretraining world, like the paper's Gazebo world: flat ground with cylindrical trees
# (paper, "Simulation"). 40 m x 40 m, trees generated from a fixed seed, a few listed near the start
# so that every run meets some early.
bounds: [-20, -20, 20, 20]
start: [0, 0, 0]
obstacles:
  - {type: tree, center: [4.0, 0.6], radius: 0.25, height: 5.0}
  - {type: tree, center: [6.5, -1.5], radius: 0.3, height: 4.5}
  - {type: tree, center: [3.0, 3.5], radius: 0.2, height: 4.0}
  - {type: tree, center: [-3.5, 2.0], radius: 0.25, height: 5.5}
  - {type: tree, center: [0.5, -4.0], radius: 0.2, height: 4.0}
regions:
  train: [-18, -18, 18, 18]
generate:
  - {region: [-19, -19, 19, 19], seed: 11, trees: 70}
