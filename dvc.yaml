# Each stage runs its notebook with papermill, passing the params it lists, then renders
# the executed notebook to HTML without code (reports/NN_*.html).
stages:
  import:
    cmd: >-
      mkdir -p reports && papermill -k python3 --log-level WARNING notebooks/01_import.ipynb reports/01_import.ipynb
      -p source ${import.source} -p on_error ${import.on_error} -p min_frames ${import.min_frames}
      -p release_depth_bits ${import.release_depth_bits} -p catalogue '${import.catalogue}'
      -p light_max_g ${import.light_max_g} -p heavy_min_g ${import.heavy_min_g}
      -p out_dir build/import -p metrics_path reports/metrics/import.json
      && jupyter nbconvert --log-level WARN --to html --no-input
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/01_import.ipynb
    deps:
      - notebooks/01_import.ipynb
      - cpdyn/capture_import.py
      - cpdyn/figures.py
      - ${import.source}
    params:
      - import.source
      - import.on_error
      - import.min_frames
      - import.release_depth_bits
      - import.catalogue
      - import.light_max_g
      - import.heavy_min_g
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
      && jupyter nbconvert --log-level WARN --to html --no-input
      --TagRemovePreprocessor.remove_all_outputs_tags=remove_output reports/02_segment.ipynb
    deps:
      - notebooks/02_segment.ipynb
      - cpdyn/segmentation.py
      - cpdyn/figures.py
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
