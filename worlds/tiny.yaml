# A tiny world for tests and quick looks: one of each terrain type near the start.
bounds: [-10, -10, 10, 10]
start: [0, 0, 0]
terrain:
  - {type: tall_grass, circle: {center: [4, 3], radius: 1.8}}
  - {type: mud, polygon: [[-2, -5], [1, -6], [2, -3], [-1, -2.5]]}
obstacles:
  - {type: shrub, center: [5, -2], radius: 0.6, height: 1.0}
  - {type: tree, center: [-4, 4], radius: 0.25, height: 4.0}
  - {type: rock, center: [-5, -3], radius: 0.35}
regions: {train: [-9, -9, 9, 9]}
waypoints: [[3, 0], [6, 4]]
