# Held-out occlusion stress test: every target in one of the bins L0-L3 with equal quotas
# (render one split per level with --occlusion-level 0..3 and --split, or mixed here).
name: c2f-occlusion-levels
resolution: [640, 480]
samples: 16
categories: [car]
layout: physical  # objects on the ground, resting, no interpenetration
targets_per_scene: [1, 3]
template: studio
occlusion:
  level: mixed
  quotas: {0: 0.25, 1: 0.25, 2: 0.25, 3: 0.25}
  max_tries: 8
