# cpdyn parameters, one section per DVC stage (each stage lists the sections it reads). Every value is
# set here and only here: each section is a dataclass in cpdyn/params_schema.py; cpdyn/config.py reads and checks it.
# Default profile: the bundled synthetic sample (data/captures: 160x120, 40 frames per drop at 10 Hz),
# sized for a 2-core CPU. The real dataset: see docs/real-data.md.

import:
  source: data/captures        # raw capture sessions or the published release layout
  on_error: fail               # fail | skip (skipped files are listed in the report)
  min_frames: 4                # LSTM window of 3 frames + the predicted frame
  release_depth_bits: auto     # auto | 8 | 16 (release layout only; raw depth is always 16-bit)
  catalogue: ""                # garment catalogue CSV for release data without split CSVs
  light_max_g: 180             # weight classes: light < 180 g <= medium <= 300 g < heavy
  heavy_min_g: 300
  max_image_pixels: 16777216    # an image whose header declares more pixels (4096x4096) is refused before decoding

segment:
  hue_min: 35                  # OpenCV HSV: hue 0..179; green background/sleeve in [hue_min, hue_max]
  hue_max: 90
  sat_min: 120
  val_min: 40
  open_px: 3
  close_px: 5
  min_component_frac: 0.002
  crop: frame                  # frame: a box per frame (the garment fills the input) | video: one box per drop | none
  input_px: 64                 # model input side, pixels (AlexNet depth maps 256x3x3); 256 at paper scale (256x15x15)
  pad_frac: 0.08               # margin around the garment's crop box, as a share of its side
  iou_target: 0.95             # the mean mask IoU (against the simulator's masks) the reports ask for

ablation:
  backbones: compact,alexnet,vgg16,resnet18  # comma-separated: compact, compact-wide (cpdyn's), alexnet, vgg16, resnet18
  modalities: depth,rgb               # comma-separated: depth, rgb
  tasks: shape,weight
  networks: joint              # joint: one network with a shape and a weight head; separate: one network per task (the paper)
  folds: all                   # leave-one-garment-out folds (fold k holds garment k of every shape out): all (1,2,3,4):
                               # the selected extractor and steps 4-5 on each, figures pooled over 20 garments; 1: the paper's split
  weights: none                # none (random init, every layer trains), imagenet (paper: frozen trunk), or a state-dict path
  head: "1024,256"             # CPU profile: Linear in-1024-256-n. paper: Linear in-9216-512-n (the paper profile; 12x the time here)
  pool: "3"                    # AlexNet/VGG16 pooling side: at 64 px AlexNet's depth map is 3x3, which torchvision's 6x6 only copies 4x; paper: backbone
  epochs: 20                   # the extractor on every fold, whichever cell won; paper: 35 (the best validation epoch is kept)
  batch_size: 64               # paper: 100
  optimiser: adamw             # paper: sgd (lr 0.001, momentum 0.9) on pretrained features; adam(w) trains random init
  lr: 0.003                    # the peak of the one-cycle schedule (compact, resnet18: every backbone not in backbone_lr)
  backbone_lr: "alexnet:0.0001,vgg16:0.0001"  # a backbone's own peak rate: the two without batch norm (docs/study.md's sweep)
  momentum: 0.9
  weight_decay: 0.05
  schedule: onecycle           # onecycle (warm-up, cosine decay, stepped per batch) | constant (the paper's)
  precision: fp32              # fp32 on every machine (the reference); bf16: autocast, an explicit choice (AMX CPUs, GPUs)
  val_garments: 1              # whole training garments of each shape that validate (best epoch, every recipe choice)
  seed: 42
  seeds: 3                     # every grid cell trains with seeds 42, 43, 44 (initialisation and data order), and so
                               # does fold 1's extractor (its spread); the other folds' extractors with seed 42
  select: best                 # the extractor handed to step 4: the grid's best candidate cell on the validation garments
                               # (cross-entropy), or a cell, e.g. alexnet-depth
  extractors: all              # the candidates: the grid's cells of these backbones (all: every backbone of the grid)
  depth_input: garment         # garment: depth relative to the garment's median (0.5), +-300 mm; paper: depth / 4 m (the original)
  augment_rotate_deg: 20       # on-the-fly augmentation of the training frames; 0 / false / 0 / 0 is the paper's (none)
  augment_flip: true
  augment_scale: 0.1
  augment_depth_noise: 0.01
  select_epoch: best           # best: keep the epoch with the best validation accuracy; last: the paper's
  frame_stride: 4              # the extractor on every fold trains and validates on every k-th frame of each drop; paper: 1
  grid_frame_stride: 8         # every cell of the grid (Tables 1 and 2) trains and validates on every k-th frame of each drop
  grid_epochs: 8               # ... for this many epochs (frame_stride and epochs equal to these: the grid's cell is fold 1's extractor)
  grid_test_stride: 4          # the grid's cells are tested on every k-th frame of the unseen garments (1..4); the extractor on every one
  n_boot: 2000                 # resamples of the grid's garment-level 95 % intervals (cluster bootstrap)
  learning_curve: "2"          # the selected cell again with this many training drops per garment ("" for none)

lstm:
  epochs: 10                   # paper: 35
  batch_size: 32               # windows per step (cached scheme)
  lr: 0.0001                   # Adam, as the paper
  step_size: 15                # StepLR, as the paper
  gamma: 0.1
  window: 3
  ce_weight: 1000.0
  scheme: cached               # cached (backbone once per frame, batched windows) or per_window (the original)
  precision: fp32
  seed: 42
  seeds: 3                     # every model trains with seeds 42, 43, 44; a verdict must hold over them (step 5)
  models: paper,sequence,motion,frame  # paper: the LSTM above; sequence: a GRU classifying at every frame; motion: a frame
                               # and its change; frame: the motion model with its change inputs at zero (its control)
  sequence_hidden: 128         # the sequence and motion models (chosen on the validation drops: docs/study.md)
  sequence_epochs: 30          # the best validation epoch is kept
  sequence_lr: 0.001           # Adam
  sequence_batch_size: 32      # videos per step

continuous:
  window: 3
  margin: 0.2                  # early stop: leading MA beats the runner-up by margin ...
  patience: 3                  # ... for patience consecutive windows
  n_boot: 2000
  precision: fp32
  seed: 42

report:                        # the study's targets (shares): step 5 decides them (reports/metrics/verdicts.json)
  target_val_shape: 0.70       # shape, seen garments (validation drops, per frame)
  target_shape: 0.70           # shape, unseen garments (continuous) ...
  target_shape_lower: 0.40     # ... with the 95 % interval's lower bound above this
  target_weight: 0.65          # weight, unseen garments (continuous), lower bound above chance and majority

run:                           # how the training stages run; results do not depend on it (checkpoints are reused)
  device: auto                 # auto (a GPU if there is one), cpu, cuda, cuda:1 ...
  nproc: 1                     # above 1: train under torchrun with this many processes (DDP)
  fold_processes: 2            # step 4: processes that train folds at once on the CPU (up to its cores); every
                               # step-4 model trains on one thread, so its numbers are the same for any value
