# cpdyn parameters, one section per DVC stage (each stage lists exactly the keys it uses).
# Default profile: the bundled synthetic sample (data/captures, QVGA, 16 frames per drop),
# sized for a 2-core CPU. The real dataset: see README "Importing the real dataset".

import:
  source: data/captures        # raw capture sessions or the published release layout
  on_error: fail               # fail | skip (skipped files are listed in the report)
  min_frames: 4                # LSTM window of 3 frames + the predicted frame
  release_depth_bits: auto     # auto | 8 | 16 (release layout only; raw depth is always 16-bit)
  catalogue: ""                # garment catalogue CSV for release data without split CSVs
  light_max_g: 180             # weight classes: light < 180 g <= medium <= 300 g < heavy
  heavy_min_g: 300

segment:
  hue_min: 35                  # OpenCV HSV: hue 0..179; green background/sleeve in [hue_min, hue_max]
  hue_max: 90
  sat_min: 120
  val_min: 40
  open_px: 3
  close_px: 5
  min_component_frac: 0.002
  crop: video                  # video | frame | none
  size: 64                     # model input side; 256 at paper scale
