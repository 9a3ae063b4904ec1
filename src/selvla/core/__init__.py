"""Names, errors and small utilities shared by every part. Knows nothing of MuJoCo or models."""
