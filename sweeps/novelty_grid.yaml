# The Novelty-Search paper's hyperparameter grid on Point Maze (section 4.2.2): goal buffer 1e3 /
# 1e4 / 1e5 emptied (`reset`) or first-in-first-out (`fifo`) when full, |X| (candidates per
# generation) and k (neighbours of the novelty score) in {3, 5, 10}, generations in {1, 3, 10};
# against PEG with MPPI ("the default one" there) and MEGA. 162 novelty cells + 2 baselines,
# x 3 seeds = 492 trials of 600,000 env steps each at the cpu preset: a cluster's job
# (peg sweep sweeps/novelty_grid.yaml --address HOST:PORT). For a reduced grid, copy this file
# and shorten the lists.
dir: runs/sweeps/novelty_grid
base:
  env: pointmaze
  preset: [cpu]
  steps: 600000
grid:
  - method: novelty
    novelty.buffer_size: [1000, 10000, 100000]
    novelty.full_policy: [fifo, reset]
    novelty.candidates: [3, 5, 10]
    novelty.neighbors: [3, 5, 10]
    novelty.generations: [1, 3, 10]
  - method: peg
    planner.kind: mppi
  - method: mega
seeds: [0, 1, 2]
resources: {cpu: 1, gpu: 0}
