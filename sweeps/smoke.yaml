# A tiny sweep for the tests and for trying `peg sweep`: 2 methods x 2 seeds of the debug preset,
# 300 env steps each with an evaluation every 2 episodes (about 15 s per trial on one core).
dir: runs/sweeps/smoke
base:
  env: pointmaze
  preset: [debug]
  steps: 300
  prefill: 100
  eval_every: 2
grid:
  method: [peg, novelty]
seeds: [0, 1]
resources: {cpu: 1, gpu: 0}
