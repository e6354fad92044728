"""Models: PyTorch nets that see images and know nothing of the simulator."""
