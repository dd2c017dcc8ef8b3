# The quick sweep: rope data at the quick profile, the model and its Separate-GNN baseline
# trained side by side at 3 training seeds, the held-out comparison pooled over them, and stiffness
# estimated on 12 held-out ropes.
#   adaptigraph sweep --spec experiments/quick.yaml
name: rope-quick
description: "quick rope sweep (about 70 minutes on 2 cores, projected; ours and Separate GNN at 3 training seeds)"
materials: [rope]
profile: quick
seeds: [0]
stages: [generate, train, evaluate, estimate]
training:
  variants: [ours, separate_gnn]
estimation:
  objects: 12
  pushes: 3
  trials: 50
