# c2f demo: held-out test scenes; render one split per level with --occlusion-level 0..3.
name: c2f-demo-test
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
occlusion:
  level: "0"
  max_tries: 8
