"""Training the intent LSTM with PyTorch and exporting it to the one-step ONNX model
(docs/training.md). The only package besides ``hrc.bench.inference`` that imports torch."""
