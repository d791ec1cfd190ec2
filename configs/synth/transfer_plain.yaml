# Transfer test: demo_test.yaml with single-colour bodies and no part colours (glass, tyres and
# lamps painted with the body: a uniformly coloured car), which training (demo_train.yaml,
# diverse.yaml) never sees: there every car keeps its part colours.
name: c2f-transfer-plain
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
body_texture_p: 0.0
part_colors_p: 0.0
occlusion:
  level: "0"
  max_tries: 8
