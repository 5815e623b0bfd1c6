"""Scripts and data for the GPU machine (run by ``train/device/bench.sh``)."""
