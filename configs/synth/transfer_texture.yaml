# Transfer test: demo_test.yaml with every car body an image texture from the texture source
# (the built-in one here; `textures: DTD_FOLDER` for the DTD release, as SyntheticP3D).
# diverse.yaml never textures a body; demo_train.yaml's random slot materials texture about a
# third of them (today's mix), so this set is unseen for diverse.yaml only.
name: c2f-transfer-texture
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
body_texture_p: 1.0
occlusion:
  level: "0"
  max_tries: 8
