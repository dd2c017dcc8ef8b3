# Paper scale: 1000 rope episodes per seed, 30 epochs, 200 held-out objects per seed, three seeds.
# Hours on 2 cores; meant for a cluster (set cluster.scheduler to a Dask scheduler's address).
name: rope-paper
description: paper-scale rope sweep over three seeds
materials: [rope]
profile: paper
seeds: [0, 1, 2]
stages: [generate, train, evaluate, estimate]
training:
  variants: [ours, separate_gnn]
estimation:
  objects: 200
  pushes: 3
  trials: 50
cluster:
  scheduler: null      # e.g. tcp://127.0.0.1:8786
  workers: null        # simulation processes per data set (default: one per core)
