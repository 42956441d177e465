# Each stage runs its notebook with papermill (python -m cpdyn.notebook_run: papermill's command line, a failed
# cell shown as the notebook shows it), then renders the executed notebook to HTML without code
# (reports/NN_*.html). A notebook reads its own section of params.yaml (cpdyn.config); the
# command passes only the params file and the stage's folders, and params: lists what it reads.
stages:
  # First: every section and key of params.yaml, checked whenever the file's bytes (or the checker) change, so
  # that a key DVC never compares (size, nfiles) or an unknown one fails before any stage can be skipped. It
  # writes the same bytes each time, so the stages after it rerun only for their own params, and dvc status
  # says "up to date" after a complete dvc repro.
  check_params:
    cmd: python -m cpdyn.params_check params.yaml --out build/params_checked.txt
    deps:
      - params.yaml
      - cpdyn/ablation/__init__.py
      - cpdyn/ablation/grid.py
      - cpdyn/atomic.py
      - cpdyn/checkpoints.py
      - cpdyn/config.py
      - cpdyn/dynamics/__init__.py
      - cpdyn/dynamics/registry.py
      - cpdyn/errors.py
      - cpdyn/frames.py
      - cpdyn/labels.py
      - cpdyn/models.py
      - cpdyn/params_check.py
      - cpdyn/params_schema.py
      - cpdyn/progress.py
      - cpdyn/run_spec.py
      - cpdyn/sections/ablation.py
      - cpdyn/sections/capture_import.py
      - cpdyn/sections/continuous.py
      - cpdyn/sections/lstm.py
      - cpdyn/sections/report.py
      - cpdyn/sections/run.py
      - cpdyn/sections/segment.py
      - cpdyn/segmented.py
      - cpdyn/splits.py
      - cpdyn/stage_files.py
      - cpdyn/tables.py
      - cpdyn/training.py
    outs:
      - build/params_checked.txt:
          cache: false

  import:
    cmd: >-
      mkdir -p reports && python -m cpdyn.notebook_run -k python3 --log-level WARNING notebooks/01_import.ipynb reports/01_import.ipynb
      -p params_path params.yaml -p out_dir build/import -p metrics_path reports/metrics/import.json
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/01_import.ipynb
    deps:
      - notebooks/01_import.ipynb
      - notebooks/templates/offline.html.j2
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
      - build/params_checked.txt
      - ${import.source}
    params:
      - import
    outs:
      - build/import
      - reports/01_import.ipynb
      - reports/01_import.html
    metrics:
      - reports/metrics/import.json:
          cache: false

  segment:
    cmd: >-
      mkdir -p reports && python -m cpdyn.notebook_run -k python3 --log-level WARNING notebooks/02_segment.ipynb reports/02_segment.ipynb
      -p params_path params.yaml -p manifest_path build/import/manifest.csv -p out_dir build/segment
      -p metrics_path reports/metrics/segment.json
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/02_segment.ipynb
    deps:
      - notebooks/02_segment.ipynb
      - notebooks/templates/offline.html.j2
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
      - build/import
    params:
      - segment
    outs:
      - build/segment
      - reports/02_segment.ipynb
      - reports/02_segment.html
    metrics:
      - reports/metrics/segment.json:
          cache: false

  ablation:
    cmd: >-
      mkdir -p reports && python -m cpdyn.notebook_run -k python3 --log-level WARNING notebooks/03_ablation.ipynb reports/03_ablation.ipynb
      -p params_path params.yaml -p videos_csv build/import/videos.csv -p segment_dir build/segment
      -p out_dir build/ablation -p checkpoint_dir build/checkpoints/ablation -p metrics_path reports/metrics/ablation.json
      -p grid_path reports/ablation_grid.json -p plots_dir reports/plots/ablation -p progress console
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/03_ablation.ipynb
    deps:
      - notebooks/03_ablation.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/ablation
      - cpdyn/atomic.py
      - cpdyn/augment.py
      - cpdyn/checkpoints.py
      - cpdyn/config.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/frames.py
      - cpdyn/labels.py
      - cpdyn/launch.py
      - cpdyn/metrics.py
      - cpdyn/models.py
      - cpdyn/params_schema.py
      - cpdyn/progress.py
      - cpdyn/run_spec.py
      - cpdyn/sections/ablation.py
      - cpdyn/sections/run.py
      - cpdyn/segmented.py
      - cpdyn/splits.py
      - cpdyn/spread.py
      - cpdyn/stage_files.py
      - cpdyn/tables.py
      - cpdyn/torchrun.py
      - cpdyn/training.py
      - cpdyn/weights.py
      - build/import/videos.csv
      - build/segment
    params:
      - ablation
      - run
    outs:
      - build/ablation
      - reports/ablation_grid.json:
          cache: false
      - reports/03_ablation.ipynb
      - reports/03_ablation.html
    metrics:
      - reports/metrics/ablation.json:
          cache: false
    plots:
      - reports/plots/ablation:
          cache: false
          x: epoch
          y: val_acc

  lstm:
    cmd: >-
      mkdir -p reports && python -m cpdyn.notebook_run -k python3 --log-level WARNING notebooks/04_lstm.ipynb reports/04_lstm.ipynb
      -p params_path params.yaml -p videos_csv build/import/videos.csv -p segment_dir build/segment
      -p ablation_dir build/ablation -p out_dir build/lstm -p checkpoint_dir build/checkpoints/lstm
      -p metrics_path reports/metrics/lstm.json -p plots_dir reports/plots/lstm -p progress console
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/04_lstm.ipynb
    deps:
      - notebooks/04_lstm.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/atomic.py
      - cpdyn/checkpoints.py
      - cpdyn/config.py
      - cpdyn/dynamics/__init__.py
      - cpdyn/dynamics/feature_cache.py
      - cpdyn/dynamics/frozen_head.py
      - cpdyn/dynamics/lstm_cell.c
      - cpdyn/dynamics/lstm_kernel.py
      - cpdyn/dynamics/motion.py
      - cpdyn/dynamics/paper_lstm.py
      - cpdyn/dynamics/registry.py
      - cpdyn/dynamics/run.py
      - cpdyn/dynamics/stacked.py
      - cpdyn/dynamics/stacked_ops.py
      - cpdyn/dynamics/train.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/frames.py
      - cpdyn/labels.py
      - cpdyn/launch.py
      - cpdyn/models.py
      - cpdyn/params_schema.py
      - cpdyn/progress.py
      - cpdyn/sections/lstm.py
      - cpdyn/sections/run.py
      - cpdyn/segmented.py
      - cpdyn/splits.py
      - cpdyn/stage_files.py
      - cpdyn/tables.py
      - cpdyn/torchrun.py
      - cpdyn/training.py
      - cpdyn/workers.py
      - build/import/videos.csv
      - build/segment
      - build/ablation
    params:
      - lstm
      - run
    outs:
      - build/lstm
      - reports/04_lstm.ipynb
      - reports/04_lstm.html
    metrics:
      - reports/metrics/lstm.json:
          cache: false
    plots:
      - reports/plots/lstm:
          cache: false
          x: epoch
          y: val_acc

  continuous:
    cmd: >-
      mkdir -p reports && python -m cpdyn.notebook_run -k python3 --log-level WARNING notebooks/05_continuous.ipynb reports/05_continuous.ipynb
      -p params_path params.yaml -p videos_csv build/import/videos.csv -p segment_dir build/segment
      -p manifest_csv build/import/manifest.csv
      -p ablation_dir build/ablation -p lstm_dir build/lstm -p out_dir build/continuous
      -p metrics_path reports/metrics/continuous.json -p summary_path reports/continuous_summary.json
      -p dynamics_path reports/metrics/dynamics.json -p ablation_metrics_path reports/metrics/ablation.json
      -p verdicts_path reports/metrics/verdicts.json
      -p plots_dir reports/plots/continuous -p progress console
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/05_continuous.ipynb
    deps:
      - notebooks/05_continuous.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/atomic.py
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
      - cpdyn/evaluation
      - cpdyn/figures.py
      - cpdyn/frames.py
      - cpdyn/labels.py
      - cpdyn/metrics.py
      - cpdyn/models.py
      - cpdyn/params_schema.py
      - cpdyn/phases.py
      - cpdyn/progress.py
      - cpdyn/run_spec.py
      - cpdyn/sections/continuous.py
      - cpdyn/sections/report.py
      - cpdyn/sections/run.py
      - cpdyn/segmented.py
      - cpdyn/splits.py
      - cpdyn/stage_files.py
      - cpdyn/tables.py
      - cpdyn/training.py
      - build/import/videos.csv
      - build/import/manifest.csv
      - build/segment
      - build/ablation
      - build/lstm
      - reports/metrics/ablation.json
    params:
      - continuous
      - report
      - run
    outs:
      - build/continuous
      - reports/continuous_summary.json:
          cache: false
      - reports/05_continuous.ipynb
      - reports/05_continuous.html
      - reports/plots/continuous:
          cache: false
    metrics:
      - reports/metrics/continuous.json:
          cache: false
      - reports/metrics/dynamics.json:
          cache: false
      - reports/metrics/verdicts.json:
          cache: false

  report:
    cmd: >-
      python -m cpdyn.notebook_run -k python3 --log-level WARNING notebooks/06_report.ipynb reports/06_report.ipynb
      -p build_dir build -p reports_dir reports -p params_path params.yaml
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output --output index reports/06_report.ipynb
    deps:
      - notebooks/06_report.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/ablation/__init__.py
      - cpdyn/ablation/figures.py
      - cpdyn/config.py
      - cpdyn/continuous.py
      - cpdyn/dynamics/__init__.py
      - cpdyn/dynamics/registry.py
      - cpdyn/errors.py
      - cpdyn/evaluation/__init__.py
      - cpdyn/evaluation/figures.py
      - cpdyn/evaluation/tables.py
      - cpdyn/figures.py
      - cpdyn/labels.py
      - cpdyn/metrics.py
      - cpdyn/params_schema.py
      - cpdyn/report/__init__.py
      - cpdyn/report/pages.py
      - cpdyn/report/provenance.py
      - cpdyn/sections/ablation.py
      - cpdyn/sections/capture_import.py
      - cpdyn/sections/continuous.py
      - cpdyn/sections/lstm.py
      - cpdyn/sections/report.py
      - cpdyn/sections/run.py
      - cpdyn/sections/segment.py
      - cpdyn/segmentation/__init__.py
      - cpdyn/segmentation/figures.py
      - cpdyn/segmented.py
      - cpdyn/spread.py
      - cpdyn/stage_files.py
      - cpdyn/tables.py
      - build/import
      - build/segment
      - build/ablation
      - build/continuous
      - reports/01_import.ipynb
      - reports/02_segment.ipynb
      - reports/03_ablation.ipynb
      - reports/04_lstm.ipynb
      - reports/05_continuous.ipynb
      - reports/metrics
      - reports/ablation_grid.json
      - reports/continuous_summary.json
      - reports/plots/continuous
    params:
      - params.yaml:
    outs:
      - reports/06_report.ipynb
      - reports/index.html

plots:
  - Continuous shape decisions (one per test sequence):
      template: confusion
      x: predicted
      y:
        reports/plots/continuous/confusion_shape.json: actual
  - Continuous weight decisions (one per test sequence):
      template: confusion
      x: predicted
      y:
        reports/plots/continuous/confusion_weight.json: actual
  - Accuracy against frames seen (shape):
      x: frames
      y:
        reports/plots/continuous/early_decision_shape.csv: accuracy
  - Accuracy against frames seen (weight):
      x: frames
      y:
        reports/plots/continuous/early_decision_weight.csv: accuracy
