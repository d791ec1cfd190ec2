# The paper's setting (docs/method.md sections 1-3): ImageNet ResNet-50 with the
# stride-8 U-Net decoder, 320 x 448 inputs, Adam lr 1e-4 / weight decay 1e-4, gradient
# accumulation 10, vertex memory momentum 0.96, clutter queue 2560, T = 0.07.
# For a GPU. ResNet-50 ImageNet weights are never downloaded: --pretrained PATH (a torchvision
# state dict), or `imagenet` with resnet50-0676ba61.pth in $TORCH_HOME/hub/checkpoints/.
data:
  image_size: [320, 448]
  workers: 8
  val_max_images: 256
augment:
  # Scale-invariance: objects centred, distance scaled by s in [0.5, 2] (log-uniform), then
  # shifted by up to +-50% (the reference trains on object-centred crops).
  center: true
  scale_range: [0.5, 2.0]
  scale_p: 0.8
  translate: 0.5
  hflip_p: 0.5
  textures: builtin
model:
  backbone: resnet50
  pretrained: imagenet
  feature_dim: 128
  decoder_channels: 256
memory:
  n_vertices: 1100
  momentum: 0.96
  clutter_size: 2560
loss:
  temperature: 0.07
  clutter_weight: 0.005
  background_weight: 0.1
optim:
  optimizer: adam
  lr: 1.0e-4
  weight_decay: 1.0e-4
  batch_size: 16
  accumulate: 10
  max_steps: 5000
  warmup_steps: 100
  schedule: cosine
  min_lr_ratio: 0.05
  clip_grad_norm: 5.0
  amp: true
log_every: 10
val_every: 250
checkpoint_every: 250
