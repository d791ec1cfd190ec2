# Transfer test: demo_test.yaml with car variants that training (demo_train.yaml, diverse.yaml)
# never sees: vans and sports cars (synth/shapes/car.py). Render one split per level with
# --occlusion-level 0..3, as demo_test.yaml.
name: c2f-transfer-shapes
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
car_variants: [van, sports]
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
occlusion:
  level: "0"
  max_tries: 8
