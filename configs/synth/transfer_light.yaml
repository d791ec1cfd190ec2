# Transfer test: demo_test.yaml lit outside every training range (demo_train.yaml: warm whites
# at 1x power, world 0.4-1.5; diverse.yaml: 3000-8000 K at 0.5-2x): very warm lights
# (1700-2500 K, sodium and candle light) at 3-6x power in a dim world (HDRI strength 0.1-0.3).
name: c2f-transfer-light
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
lights: [1, 3]
light_kelvin: [1700.0, 2500.0]
light_strength: [3.0, 6.0]
world_strength: [0.1, 0.3]
occlusion:
  level: "0"
  max_tries: 8
