# Tests: tiny renders.
name: c2f-synth-tiny
resolution: [160, 120]
samples: 4
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 2
occluder_categories: [chair]
targets_per_scene: [1, 2]
template: studio
restart_every: 3
occlusion:
  level: mixed
  max_tries: 6
