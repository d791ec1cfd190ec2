# Transfer test: demo_test.yaml with every unseen factor of the transfer_*.yaml sets at once
# (car variants van and sports, single-colour bodies without part colours, test-half photo
# backdrops, warm strong lights in a dim world, camera roll 15-30 degrees): one factor at a
# time barely moved the demo model at L0 (bench/transfer.py, docs/results.md), while other
# generators' renders, which differ in many ways together, cost it half its L0 accuracy.
name: c2f-transfer-all
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
car_variants: [van, sports]
body_texture_p: 0.0
part_colors_p: 0.0
backdrops: builtin
backdrop_subset: test
backdrop_p: 1.0
lights: [1, 3]
light_kelvin: [1700.0, 2500.0]
light_strength: [3.0, 6.0]
world_strength: [0.1, 0.3]
roll_deg: [15.0, 30.0]
occlusion:
  level: "0"
  max_tries: 8
