# Each stage runs its notebook with papermill, passing the params it lists, then renders
# the executed notebook to HTML without code (reports/NN_*.html).
stages:
  import:
    cmd: >-
      mkdir -p reports && papermill -k python3 --log-level WARNING notebooks/01_import.ipynb reports/01_import.ipynb
      -p source ${import.source} -p on_error ${import.on_error} -p min_frames ${import.min_frames}
      -p release_depth_bits ${import.release_depth_bits} -p catalogue '${import.catalogue}'
      -p light_max_g ${import.light_max_g} -p heavy_min_g ${import.heavy_min_g} -p max_image_pixels ${import.max_image_pixels}
      -p out_dir build/import -p metrics_path reports/metrics/import.json
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/01_import.ipynb
    deps:
      - notebooks/01_import.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/atomic.py
      - cpdyn/capture_import.py
      - cpdyn/continuous.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/labels.py
      - cpdyn/segmentation.py
      - cpdyn/workers.py
      - cpdyn/synth
      - ${import.source}
    params:
      - import.source
      - import.on_error
      - import.min_frames
      - import.release_depth_bits
      - import.catalogue
      - import.light_max_g
      - import.heavy_min_g
      - import.max_image_pixels
    outs:
      - build/import
      - reports/01_import.ipynb
      - reports/01_import.html
    metrics:
      - reports/metrics/import.json:
          cache: false

  segment:
    cmd: >-
      mkdir -p reports && papermill -k python3 --log-level WARNING notebooks/02_segment.ipynb reports/02_segment.ipynb
      -p manifest_path build/import/manifest.csv -p out_dir build/segment
      -p hue_min ${segment.hue_min} -p hue_max ${segment.hue_max} -p sat_min ${segment.sat_min}
      -p val_min ${segment.val_min} -p open_px ${segment.open_px} -p close_px ${segment.close_px}
      -p min_component_frac ${segment.min_component_frac} -p crop ${segment.crop} -p size ${segment.size}
      -p metrics_path reports/metrics/segment.json
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/02_segment.ipynb
    deps:
      - notebooks/02_segment.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/atomic.py
      - cpdyn/continuous.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/labels.py
      - cpdyn/segmentation.py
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
      mkdir -p reports && papermill -k python3 --log-level WARNING notebooks/03_ablation.ipynb reports/03_ablation.ipynb
      -p videos_csv build/import/videos.csv -p segment_dir build/segment -p out_dir build/ablation
      -p checkpoint_dir build/checkpoints/ablation
      -p backbones ${ablation.backbones} -p modalities ${ablation.modalities} -p tasks ${ablation.tasks}
      -p networks ${ablation.networks} -p folds ${ablation.folds} -p weights ${ablation.weights} -p head ${ablation.head}
      -p pool ${ablation.pool}
      -p epochs ${ablation.epochs} -p batch_size ${ablation.batch_size} -p optimiser ${ablation.optimiser}
      -p lr ${ablation.lr} -p momentum ${ablation.momentum} -p precision ${ablation.precision}
      -p val_frac ${ablation.val_frac} -p seed ${ablation.seed}
      -p select_backbone ${ablation.select_backbone} -p select_modality ${ablation.select_modality}
      -p depth_input ${ablation.depth_input} -p augment_rotate_deg ${ablation.augment_rotate_deg} -p augment_flip ${ablation.augment_flip} -p augment_scale ${ablation.augment_scale} -p augment_depth_noise ${ablation.augment_depth_noise} -p select_epoch ${ablation.select_epoch} -p frame_stride ${ablation.frame_stride} -p frame_stride_unselected ${ablation.frame_stride_unselected} -p learning_curve '${ablation.learning_curve}'
      -p metrics_path reports/metrics/ablation.json -p plots_dir reports/plots/ablation -p progress console
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/03_ablation.ipynb
    deps:
      - notebooks/03_ablation.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/ablation.py
      - cpdyn/atomic.py
      - cpdyn/augment.py
      - cpdyn/continuous.py
      - cpdyn/dynamics.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/frames.py
      - cpdyn/labels.py
      - cpdyn/lstm_kernel.py
      - cpdyn/models.py
      - cpdyn/progress.py
      - cpdyn/segmentation.py
      - cpdyn/splits.py
      - cpdyn/train.py
      - cpdyn/training.py
      - cpdyn/workers.py
      - build/import/videos.csv
      - build/segment
    params:
      - ablation
    outs:
      - build/ablation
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
      mkdir -p reports && papermill -k python3 --log-level WARNING notebooks/04_lstm.ipynb reports/04_lstm.ipynb
      -p videos_csv build/import/videos.csv -p segment_dir build/segment -p ablation_dir build/ablation
      -p out_dir build/lstm -p checkpoint_dir build/checkpoints/lstm
      -p epochs ${lstm.epochs} -p batch_size ${lstm.batch_size} -p lr ${lstm.lr} -p step_size ${lstm.step_size}
      -p gamma ${lstm.gamma} -p window ${lstm.window} -p ce_weight ${lstm.ce_weight} -p scheme ${lstm.scheme}
      -p precision ${lstm.precision} -p seed ${lstm.seed}
      -p metrics_path reports/metrics/lstm.json -p plots_dir reports/plots/lstm -p progress console
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/04_lstm.ipynb
    deps:
      - notebooks/04_lstm.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/ablation.py
      - cpdyn/atomic.py
      - cpdyn/augment.py
      - cpdyn/continuous.py
      - cpdyn/dynamics.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/frames.py
      - cpdyn/labels.py
      - cpdyn/lstm_kernel.py
      - cpdyn/models.py
      - cpdyn/progress.py
      - cpdyn/segmentation.py
      - cpdyn/splits.py
      - cpdyn/train.py
      - cpdyn/training.py
      - cpdyn/workers.py
      - cpdyn/lstm_cell.c
      - build/import/videos.csv
      - build/segment
      - build/ablation
    params:
      - lstm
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
      mkdir -p reports && papermill -k python3 --log-level WARNING notebooks/05_continuous.ipynb reports/05_continuous.ipynb
      -p videos_csv build/import/videos.csv -p segment_dir build/segment -p ablation_dir build/ablation
      -p lstm_dir build/lstm -p out_dir build/continuous
      -p window ${continuous.window} -p margin ${continuous.margin} -p patience ${continuous.patience}
      -p n_boot ${continuous.n_boot} -p precision ${continuous.precision} -p seed ${continuous.seed}
      -p metrics_path reports/metrics/continuous.json -p plots_dir reports/plots/continuous
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/05_continuous.ipynb
    deps:
      - notebooks/05_continuous.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/ablation.py
      - cpdyn/atomic.py
      - cpdyn/augment.py
      - cpdyn/continuous.py
      - cpdyn/dynamics.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/frames.py
      - cpdyn/labels.py
      - cpdyn/lstm_kernel.py
      - cpdyn/models.py
      - cpdyn/progress.py
      - cpdyn/segmentation.py
      - cpdyn/splits.py
      - cpdyn/training.py
      - cpdyn/workers.py
      - cpdyn/lstm_cell.c
      - build/import/videos.csv
      - build/segment
      - build/ablation
      - build/lstm
    params:
      - continuous
    outs:
      - build/continuous
      - reports/05_continuous.ipynb
      - reports/05_continuous.html
      - reports/plots/continuous:
          cache: false
    metrics:
      - reports/metrics/continuous.json:
          cache: false

  report:
    cmd: >-
      papermill -k python3 --log-level WARNING notebooks/06_report.ipynb reports/06_report.ipynb
      -p build_dir build -p reports_dir reports -p params_path params.yaml
      && jupyter nbconvert --log-level ERROR --to html --no-input --template-file notebooks/templates/offline.html.j2
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output --output index reports/06_report.ipynb
    deps:
      - notebooks/06_report.ipynb
      - notebooks/templates/offline.html.j2
      - cpdyn/atomic.py
      - cpdyn/continuous.py
      - cpdyn/errors.py
      - cpdyn/figures.py
      - cpdyn/frames.py
      - cpdyn/labels.py
      - cpdyn/report.py
      - cpdyn/segmentation.py
      - cpdyn/splits.py
      - cpdyn/workers.py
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
