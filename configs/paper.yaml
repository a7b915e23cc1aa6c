# The paper's settings for the simulator commands (mepnav-sim experiment / evaluate / course):
#   mepnav-sim experiment --quick --config configs/paper.yaml --out out/paper
# Those commands otherwise start from experiment::simulator_defaults() (docs/planner.md, "Horizon"),
# which differ from the paper in exactly these keys. The library's own defaults (Config{}) are the
# paper's already; this file is only needed for the simulator commands.
model:
  dt: 0.1              # s (paper); the simulator default plans and labels at 0.2 s
label:
  horizon: 20          # H = 2 s at dt = 0.1 s (paper); the simulator default is 20 steps of 0.2 s = 4 s
  history_spacing: 10  # grid steps between the two frames: 1 s at dt = 0.1 s
sim:
  counterfactual_sequences: 0   # executed sequences only (paper); the simulator default records 8
  counterfactual_favourites: 0  # (paper: none); the simulator default also labels the planner's 4 favourites
  counterfactual_hard_sequences: 0  # (paper: none); the simulator default labels 16 more where one reaches 0.32 m
  collection_noise_std: [0, 0]  # data collected with the planner's own noise (the simulator default collects with 0.5)
planner:
  noise_std: [0.5, 0.5]         # the paper's MPPI noise for the course too; the simulator default plans the course with 0.3
network:
  path_layers: []               # the paper's network; the simulator default reads the conv maps along each candidate's footprint
  output: paper                 # the paper's single head (Fig. 3); the simulator default predicts every e_t (per_step)
navigator:
  stuck_time: 0                 # no stuck recovery (paper); the simulator default backs up for 3 s after 1 s held
