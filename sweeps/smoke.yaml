# A tiny sweep for the tests and for trying `peg sweep`: 2 methods x 2 seeds of the debug preset,
# a few hundred env steps each (about 10 s per trial on one core).
dir: runs/sweeps/smoke
base:
  env: pointmaze
  preset: [debug]
  steps: 300
  prefill: 100
grid:
  method: [peg, novelty]
seeds: [0, 1]
resources: {cpu: 1, gpu: 0}
