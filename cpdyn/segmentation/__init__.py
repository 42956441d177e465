"""Step 2, segmentation: the HSV masks of the green background and arm (``masks``), the stage that writes
step 2's files (``run``) and its figures (``figures``)."""
