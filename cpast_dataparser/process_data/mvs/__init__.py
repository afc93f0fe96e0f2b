"""Dense multi-view stereo in torch, for pycolmap builds without CUDA (see dense_stereo.py)."""
