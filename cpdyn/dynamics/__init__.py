"""Step 4, dynamics: the stage (``run``), its training of every registered model (``train``, ``registry``),
the paper's LSTM (``paper_lstm``, its fused cell ``lstm_kernel`` and ``lstm_cell.c``), the other dynamics models
(``motion``, ``stacked``, ``stacked_ops``), the frozen classifier (``frozen_head``) and the feature cache
(``feature_cache``)."""
