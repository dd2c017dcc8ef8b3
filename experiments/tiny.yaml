# Seconds: what the tests sweep (4 episodes, a one-epoch model of width 16).
name: rope-tiny
materials: [rope]
profile: tiny
seeds: [0]
stages: [generate, train, evaluate, estimate]
training:
  variants: [ours]
estimation:
  objects: 1
  pushes: 1
  trials: 4
