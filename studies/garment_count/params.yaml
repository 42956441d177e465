# The garment-count study (cpdyn/garment_count/params.py says what each key means). Its stages read this file,
# and the curve reads the default recipe's training terms from params.yaml.
# What the captures stage draws and simulates.
catalogue:
  per_shape: 8
  catalogue_seed: 2027
  drops: 5
  frames: 40
  fps: 10
  width: 160
  height: 120
  synth_seed: 2027

# The curve: its fixed garments, its points (k garments a shape, one run a seed), the recipe's choices (the
# training terms are the default pipeline's, params.yaml's ablation: and lstm:) and the trend.
curve:
  test_per_shape: 2
  val_per_shape: 1
  split_seed: 0
  ks: "1,2,3,5"
  seeds: "42,43,44"
  subset_seed: 0
  extractor: compact-depth     # the default pipeline's selected extractor (reports/metrics/ablation.json)
  dynamics: sequence           # the GRU, step 4's sequence model
  target: 0.7
  k_max: 1000
  n_boot: 1000

# Steps 1 and 2 of the default pipeline, run on the study's captures (their keys as in params.yaml).
import:
  source: studies/garment_count/build/captures
  on_error: fail
  min_frames: 4
  release_depth_bits: auto
  catalogue: ''
  light_max_g: 180
  heavy_min_g: 300
  max_image_pixels: 16777216
segment:
  hue_min: 35
  hue_max: 90
  sat_min: 120
  val_min: 40
  open_px: 3
  close_px: 5
  min_component_frac: 0.002
  crop: frame
  input_px: 64
  pad_frac: 0.08
  iou_target: 0.95
