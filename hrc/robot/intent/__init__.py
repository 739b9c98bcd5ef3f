"""Intent recognition: features, the ONNX LSTM and the trigger policy (docs/intent.md)."""
