# The paper's grassland field (issue 7): tall grass the robot can push through and shrubs it
# cannot. The course is the paper's five waypoints relative to the start (about 70 m); the first
# lies in the train region, the other four in the test region that training never sees. Each leg's
# straight line crosses tall grass and is blocked by at least one shrub, so a planner that ignores
# terrain (goal-only) collides, and one that treats grass as an obstacle (geometric) must detour.
bounds: [-15, -15, 45, 25]
start: [0, 0, 1.5708]
waypoints: [[-3.6, 15.4], [10.3, 14.2], [25.7, 14.0], [23.7, 3.89], [34.7, -4.9]]
regions:
  train: [-14, -14, 5, 24]
  test: [6, -14, 44, 24]
terrain:
  # leg 1 (start -> 1): a grass band across the way north
  - {type: tall_grass, polygon: [[-9, 5], [5, 4.5], [5.5, 9], [-8, 9.5]]}
  # leg 2 (1 -> 2): grass around the crossing into the test region
  - {type: tall_grass, circle: {center: [4.0, 14.8], radius: 3.0}}
  # leg 3 (2 -> 3): a wide field of tall grass
  - {type: tall_grass, polygon: [[13, 9], [23, 8.5], [23.5, 19], [12.5, 19.5]]}
  # leg 4 (3 -> 4)
  - {type: tall_grass, polygon: [[20.5, 6], [29, 5.5], [29, 12], [21, 12.5]]}
  # leg 5 (4 -> 5)
  - {type: tall_grass, circle: {center: [29.0, -0.4], radius: 3.2}}
  - {type: mud, polygon: [[31, -9], [35, -10], [36, -7], [32, -6.5]]}
obstacles:
  # shrubs on the straight lines between waypoints (and a few beside them)
  - {type: shrub, center: [-1.6, 7.0], radius: 0.7, height: 1.1}
  - {type: shrub, center: [0.8, 8.2], radius: 0.5, height: 0.9}
  - {type: shrub, center: [4.0, 14.7], radius: 0.7, height: 1.2}
  - {type: shrub, center: [6.8, 16.4], radius: 0.6, height: 1.0}
  - {type: shrub, center: [18.0, 14.1], radius: 0.8, height: 1.2}
  - {type: shrub, center: [21.0, 11.8], radius: 0.6, height: 1.0}
  - {type: shrub, center: [15.5, 17.0], radius: 0.6, height: 1.0}
  - {type: shrub, center: [24.7, 9.0], radius: 0.7, height: 1.1}
  - {type: shrub, center: [29.2, -0.4], radius: 0.8, height: 1.2}
  - {type: tree, center: [12.0, 6.0], radius: 0.3, height: 5.0}
generate:
  - {region: train, seed: 1, tall_grass: 12, shrubs: 12, mud: 2, rocks: 2}
  - {region: test, seed: 2, tall_grass: 22, shrubs: 18, mud: 2, trees: 3, rocks: 2}
