# Rope and box at the quick profile: ONE material- and property-conditioned model over both data sets
# (the paper's claim), against Separate GNN (one per material), Unified GNN (both, no material or phi)
# and ours trained on each material alone; one comparison table per material; the rope's stiffness and
# the box's centre of pressure estimated on 12 held-out objects each.
#   adaptigraph sweep --spec experiments/quick-two.yaml
name: rope-box-quick
description: "quick rope + box sweep: one model over both materials, its baselines, per-material tables"
materials: [rope, box]
profile: quick
seeds: [0]
stages: [generate, train, evaluate, estimate]
training:
  variants: [ours]
  seeds: 1
  joint: true
estimation:
  objects: 12
  pushes: 3
  trials: 50
