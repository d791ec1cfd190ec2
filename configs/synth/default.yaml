# Training data: 640x480, 16 spp, 1-3 targets per scene, mixed occlusion levels.
name: c2f-synth-default
resolution: [640, 480]
samples: 16
categories: [car]
layout: physical  # objects on the ground, resting, no interpenetration
targets_per_scene: [1, 3]
template: studio
occlusion:
  level: mixed
  quotas: {0: 0.4, 1: 0.2, 2: 0.2, 3: 0.2}
