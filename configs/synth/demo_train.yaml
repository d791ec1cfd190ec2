# c2f demo: training scenes (small renders, mostly light occlusion).
name: c2f-demo-train
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
occlusion:
  level: mixed
  quotas: {0: 0.5, 1: 0.3, 2: 0.2}
  max_tries: 6
