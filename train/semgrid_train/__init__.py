"""Training, ONNX export and prediction for semgrid's DeepLabV3 models.

The models take a grid map of one LiDAR scan (some of its five layers, 501 x 1001 cells of
0.1 m) and predict one of 12 classes per cell. Files written by ``export`` follow the model
contract, version 1 (see :mod:`semgrid_train.contract`), which ``semgrid`` (Rust) and
``predict`` here read back.
"""

__version__ = "0.1.0"
