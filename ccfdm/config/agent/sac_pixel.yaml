# SAC-pixel: SAC on raw pixels with NO augmentation (the paper's "SAC-Pixel" column).
# Renders 84x84 directly, as SAC-AE's pixel SAC baseline; CURL minus its loss would be RAD.
defaults:
  - _sac_core
  - _self_
_target_: baselines.sac_pixel.SACPixelAgent
name: sac_pixel
render_size: 84
crop_size: 84
augmentation: none
