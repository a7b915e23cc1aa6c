# The paper's settings for the simulator commands (mepnav-sim experiment / evaluate / course):
#   mepnav-sim experiment --quick --config configs/paper.yaml --out out/paper
# Those commands otherwise start from experiment::simulator_defaults() (docs/planner.md, "Horizon"),
# which differ from the paper in exactly these keys. The library's own defaults (Config{}) are the
# paper's already; this file is only needed for the simulator commands.
label:
  horizon: 20          # H = 2 s at dt = 0.1 s (paper); the simulator default is 40 (4 s)
sim:
  counterfactual_sequences: 0   # executed sequences only (paper); the simulator default records 8
