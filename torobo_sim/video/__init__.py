"""Videos and pictures rendered with MuJoCo: a run's log encoded to MP4 (``episode.py``), the
hold posture to a PNG (``posture.py``)."""
