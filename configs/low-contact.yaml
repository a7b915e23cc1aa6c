# Fewer contacts, a few successes fewer (docs/results.md, "Session 14"): the simulator commands plan the
# course with sampling noise std 0.3 while the training data is still collected with the paper's 0.5, so
# the networks are the very ones the defaults train (bit for bit; a --weights file trained with the
# defaults can be driven with this file):
#   mepnav-sim evaluate --world worlds/grassland.yaml --quick --train-seeds 0-14 --ensemble 5 --config configs/low-contact.yaml --out out/low-contact
# Measured with ensembles of five on the main course seeds: 1.24 contacts per attempt against 2.05 at
# the default 0.5, and 146 against 159 successes of 180 (paired, same networks and seeds).
planner:
  noise_std: [0.3, 0.3]          # the course (and mepnav-sim course) samples narrowly
sim:
  collection_noise_std: [0.5, 0.5]  # the on-policy iterations and mepnav-sim run collect with the paper's noise
