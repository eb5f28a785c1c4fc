"""imfloco from Python: the Ray driver for the study (`imfloco.ray_study`)."""
