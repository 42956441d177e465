# The garment-count study: its own captures (a drawn catalogue, simulated), imported and segmented by the default
# pipeline's notebooks, and the curve (accuracy on fixed unseen garments against the training garments a shape).
# Run from the repository's root: dvc repro studies/garment_count/dvc.yaml
# Every value is in studies/garment_count/params.yaml; the default pipeline (dvc.yaml) is untouched.
stages:
  captures:
    wdir: ../..
    cmd: python -m cpdyn.garment_count.captures studies/garment_count/params.yaml --out studies/garment_count/build/captures --quiet
    deps:
      - cpdyn/atomic.py
      - cpdyn/capture_import
      - cpdyn/config.py
      - cpdyn/errors.py
      - cpdyn/garment_count/__init__.py
      - cpdyn/garment_count/captures.py
      - cpdyn/garment_count/catalogue.py
      - cpdyn/garment_count/params.py
      - cpdyn/labels.py
      - cpdyn/params_schema.py
      - cpdyn/sections/capture_import.py
      - cpdyn/stage_files.py
      - cpdyn/synth
      - cpdyn/tables.py
      - cpdyn/workers.py
    params:
      - studies/garment_count/params.yaml:
          - catalogue
          - import.light_max_g
          - import.heavy_min_g
    outs:
      - studies/garment_count/build/captures

  import:
    wdir: ../..
    cmd: >-
      mkdir -p studies/garment_count/reports && python -m cpdyn.notebook_run -k python3 --log-level WARNING
      notebooks/01_import.ipynb studies/garment_count/reports/01_import.ipynb
      -p params_path studies/garment_count/params.yaml -p out_dir studies/garment_count/build/import
      -p metrics_path studies/garment_count/reports/metrics/import.json
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/garment_count.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output studies/garment_count/reports/01_import.ipynb
    deps:
      - notebooks/01_import.ipynb
      - notebooks/templates/offline.html.j2
      - notebooks/templates/garment_count.html.j2
      - studies/garment_count/build/captures
      - cpdyn/atomic.py
      - cpdyn/capture_import
      - cpdyn/config.py
      - cpdyn/errors.py
      - cpdyn/labels.py
      - cpdyn/params_schema.py
      - cpdyn/sections/capture_import.py
      - cpdyn/stage_files.py
      - cpdyn/synth/camera.py
      - cpdyn/synth/cloth.py
      - cpdyn/synth/garments.py
      - cpdyn/synth/preview.py
      - cpdyn/synth/render.py
      - cpdyn/synth/simulate.py
      - cpdyn/tables.py
      - cpdyn/workers.py
    params:
      - studies/garment_count/params.yaml:
          - import
    outs:
      - studies/garment_count/build/import
      - studies/garment_count/reports/01_import.ipynb
      - studies/garment_count/reports/01_import.html
    metrics:
      - studies/garment_count/reports/metrics/import.json:
          cache: false

  segment:
    wdir: ../..
    cmd: >-
      mkdir -p studies/garment_count/reports && python -m cpdyn.notebook_run -k python3 --log-level WARNING
      notebooks/02_segment.ipynb studies/garment_count/reports/02_segment.ipynb
      -p params_path studies/garment_count/params.yaml -p manifest_path studies/garment_count/build/import/manifest.csv
      -p out_dir studies/garment_count/build/segment -p metrics_path studies/garment_count/reports/metrics/segment.json
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/garment_count.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output studies/garment_count/reports/02_segment.ipynb
    deps:
      - notebooks/02_segment.ipynb
      - notebooks/templates/offline.html.j2
      - notebooks/templates/garment_count.html.j2
      - studies/garment_count/build/import
      - cpdyn/atomic.py
      - cpdyn/config.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/labels.py
      - cpdyn/params_schema.py
      - cpdyn/sections/segment.py
      - cpdyn/segmentation/__init__.py
      - cpdyn/segmentation/figures.py
      - cpdyn/segmentation/masks.py
      - cpdyn/segmentation/run.py
      - cpdyn/segmented.py
      - cpdyn/stage_files.py
      - cpdyn/tables.py
      - cpdyn/workers.py
    params:
      - studies/garment_count/params.yaml:
          - segment
    outs:
      - studies/garment_count/build/segment
      - studies/garment_count/reports/02_segment.ipynb
      - studies/garment_count/reports/02_segment.html
    metrics:
      - studies/garment_count/reports/metrics/segment.json:
          cache: false

  curve:
    wdir: ../..
    cmd: >-
      mkdir -p studies/garment_count/reports && python -m cpdyn.notebook_run -k python3 --log-level WARNING
      notebooks/garment_count_curve.ipynb studies/garment_count/reports/curve.ipynb
      -p params_path studies/garment_count/params.yaml -p recipe_path params.yaml
      -p videos_csv studies/garment_count/build/import/videos.csv -p segment_dir studies/garment_count/build/segment
      -p out_dir studies/garment_count/build/curve -p checkpoint_dir studies/garment_count/build/checkpoints/curve
      -p metrics_path studies/garment_count/reports/metrics/curve.json
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/garment_count.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output studies/garment_count/reports/curve.ipynb
    deps:
      - notebooks/garment_count_curve.ipynb
      - notebooks/templates/offline.html.j2
      - notebooks/templates/garment_count.html.j2
      - studies/garment_count/build/import
      - studies/garment_count/build/segment
      - cpdyn/ablation/__init__.py
      - cpdyn/ablation/grid.py
      - cpdyn/ablation/train.py
      - cpdyn/atomic.py
      - cpdyn/augment.py
      - cpdyn/checkpoints.py
      - cpdyn/config.py
      - cpdyn/continuous.py
      - cpdyn/dynamics/__init__.py
      - cpdyn/dynamics/feature_cache.py
      - cpdyn/dynamics/frozen_head.py
      - cpdyn/dynamics/lstm_cell.c
      - cpdyn/dynamics/lstm_kernel.py
      - cpdyn/dynamics/motion.py
      - cpdyn/dynamics/paper_lstm.py
      - cpdyn/dynamics/registry.py
      - cpdyn/dynamics/stacked.py
      - cpdyn/dynamics/stacked_ops.py
      - cpdyn/dynamics/train.py
      - cpdyn/errors.py
      - cpdyn/frames.py
      - cpdyn/garment_count/__init__.py
      - cpdyn/garment_count/curve.py
      - cpdyn/garment_count/figures.py
      - cpdyn/garment_count/params.py
      - cpdyn/garment_count/points.py
      - cpdyn/garment_count/run.py
      - cpdyn/labels.py
      - cpdyn/metrics.py
      - cpdyn/models.py
      - cpdyn/params_schema.py
      - cpdyn/progress.py
      - cpdyn/run_spec.py
      - cpdyn/sections/ablation.py
      - cpdyn/sections/lstm.py
      - cpdyn/segmented.py
      - cpdyn/splits.py
      - cpdyn/stage_files.py
      - cpdyn/tables.py
      - cpdyn/training.py
      - cpdyn/weights.py
    params:
      - studies/garment_count/params.yaml:
          - curve
      - params.yaml:
          - ablation.tasks
          - ablation.networks
          - ablation.weights
          - ablation.head
          - ablation.pool
          - ablation.depth_input
          - ablation.frame_stride
          - ablation.backbone_lr
          - ablation.epochs
          - ablation.batch_size
          - ablation.optimiser
          - ablation.lr
          - ablation.momentum
          - ablation.weight_decay
          - ablation.schedule
          - ablation.precision
          - ablation.seed
          - ablation.augment_rotate_deg
          - ablation.augment_flip
          - ablation.augment_scale
          - ablation.augment_depth_noise
          - ablation.select_epoch
          - lstm.precision
          - lstm.sequence_hidden
          - lstm.sequence_epochs
          - lstm.sequence_lr
          - lstm.sequence_batch_size
    outs:
      - studies/garment_count/build/curve
      - studies/garment_count/reports/curve.ipynb
      - studies/garment_count/reports/curve.html
    metrics:
      - studies/garment_count/reports/metrics/curve.json:
          cache: false
