"""Episode videos: a run's log rendered with MuJoCo and encoded to MP4 (``episode.py``)."""
