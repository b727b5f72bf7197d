"""The per-pixel body-part random forest: features, training, ONNX export, evaluation."""
