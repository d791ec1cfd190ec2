# cpu.yaml with the transfer augmentations on (docs/method.md section 3) and a frozen encoder:
# the same model and canvas, but every sample drawn with stronger colour jitter, camera-like
# degradations, cut-out occlusion and a replaced background, so that features learnt on
# synthetic renders depend less on their look (lighting, colours, clean pixels, the renders'
# backgrounds) and more on the object. Every op keeps K, pose and masks exact. The ImageNet
# encoder stays as it was learnt from photos; only the decoder (and the vertex features)
# learn, in 1500 steps: a frozen encoder's step costs 0.42x a learning one's, so this is
# cpu.yaml's 700 steps' wall time. `c2f demo` trains this preset, its max_steps at 30 minutes.
#
# Everything outside `augment`, `optim.max_steps` and `optim.encoder_lr_ratio` is cpu.yaml's
# (see its notes: EfficientNet-Lite0, 192 x 256, 2 CPU cores). Loading a 192 x 256 toy sample
# took a median 20.5 ms here against 19.2 ms for cpu.yaml (25.5 ms with every new op at
# p = 1; one thread, a shared 2-core machine), in the loader worker, hidden behind the
# training step.
data:
  image_size: [192, 256]
  workers: 1
  val_max_images: 48
augment:
  scale_range: [0.7, 1.4]
  scale_p: 0.5
  translate: 0.15
  hflip_p: 0.5
  textures: builtin
  # Stronger colour jitter: real photos differ far more in exposure and white balance than
  # renders of one studio; the hue shift stays moderate, as hue still tells parts apart.
  brightness: 0.5
  contrast: 0.5
  saturation: 0.6
  hue: 0.08
  # Colour-blind now and then (grey photos exist, and it forces shape cues).
  grayscale_p: 0.1
  # Defocus-like softness: renders are sharper than phone photos.
  blur_p: 0.3
  blur_sigma: [0.5, 1.5]
  # Sensor noise in 0-255 units, up to a dim indoor shot's.
  noise_p: 0.3
  noise_std: [2.0, 8.0]
  # Compression artefacts of web photos (PASCAL3D+ images are JPEGs).
  jpeg_p: 0.3
  jpeg_quality: [40, 90]
  # Cut-out occlusion: up to 2 rectangles of 5-20% of the object's box, removed from its
  # visible mask (so those vertices are trained as occluded, like a real occluder).
  erase_p: 0.4
  erase_area: [0.05, 0.2]
  erase_count: 2
  # Half the samples on a random photo / texture instead of the render's own background;
  # the labelled objects' pixels are kept bit-identical.
  background_p: 0.5
  backgrounds: builtin
model:
  backbone: efficientnet_lite0
  pretrained: imagenet
  feature_dim: 128
  decoder_channels: 128
  freeze_encoder_bn: true
memory:
  n_vertices: 1100
  momentum: 0.96
  clutter_size: 2560
optim:
  optimizer: adamw
  lr: 1.0e-3
  weight_decay: 1.0e-4
  batch_size: 8
  accumulate: 1
  max_steps: 1500
  warmup_steps: 30
  schedule: cosine
  min_lr_ratio: 0.05
  # The ImageNet encoder is frozen (weights and BatchNorm statistics; its backward pass is
  # skipped): its features were learnt from photos, and at the full 1e-3 they drift toward
  # our renders' look. Measured with bench/train_quality.py (docs/results.md), two training
  # seeds each: on the combined unseen-factor set, L0 0.36 (encoder at 1e-3, 636 steps) ->
  # 0.52 (at 1e-4, 636 steps) -> 0.50 (frozen, 1500 steps, the same wall time), and 0.58 on
  # both seeds of the larger eval seed 302; in domain, L0 0.81 -> 0.80 -> 0.90.
  encoder_lr_ratio: 0.0
  clip_grad_norm: 5.0
  amp: false
log_every: 10
val_every: 200
checkpoint_every: 200
threads: 2
