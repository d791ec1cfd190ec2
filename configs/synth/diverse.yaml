# Training data with domain randomisation on (demo_train.yaml's scale: 320x240, 8 spp): rolled
# cameras with off-centre principal points, a wide focal range, elevations down to 5 degrees
# below the targets' horizon, any body colour with varied roughness and metalness, lights of
# many colour temperatures and strengths, photo backdrops in half the scenes, and a large
# instance pool. The factors of the transfer_*.yaml test sets stay outside its ranges: car
# variants van and sports, bodies without part colours, the test half of the built-in
# backdrops, very warm or strong lights in a dim world, and rolls beyond 10 degrees. Textured
# bodies are the exception: 30% of bodies are textured (demo_train.yaml textures about a third
# as well), so transfer_texture.yaml is not out of domain for this preset.
name: c2f-diverse
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 200  # about 4 s to build, in the parent and in each worker at its start
car_variants: [sedan, hatchback, coupe, suv, pickup]
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
fov_deg: [25.0, 75.0]
elevation_deg: [-5.0, 50.0]
roll_deg: [0.0, 10.0]
principal_offset: 0.08
template: studio
body_color: any
body_texture_p: 0.3
part_colors_p: 1.0
body_roughness: [0.05, 0.6]
body_metallic: [0.0, 0.8]
lights: [1, 4]
light_kelvin: [3000.0, 8000.0]
light_strength: [0.5, 2.0]
world_strength: [0.4, 1.5]
backdrops: builtin
backdrop_subset: train
backdrop_p: 0.5
restart_every: 50  # fewer worker starts, each rebuilding the 200-car pool
occlusion:
  level: mixed
  quotas: {0: 0.5, 1: 0.3, 2: 0.2}
  max_tries: 6
