# nnmpc train --data bags/train_hummingbird --out models/sweep --sweep docs/sweep_example.yaml --workers 2
# Every combination of the grid is a trial (here 4); base holds what they share (TrainConfig's fields; its
# defaults, and threads 1, for the rest). Trials are ranked by the mean 1 s open-loop position error on the
# validation flights; the best is copied to OUT/best and evaluated on the test flights.
base:
  stride: 20          # ticks between window starts (the Hummingbird ticks at 100 Hz)
  curriculum: []      # the final window only
  max_epochs: 2       # a trial that ends by epochs gives the same figures on any worker
  max_minutes: 10     # each trial's time budget
grid:
  learning_rate: [1.0e-3, 4.0e-3]
  window: [21, 51]
