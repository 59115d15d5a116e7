"""The ONNX side: ``contract`` (interface names, opset, ``ModelDims``, ``model.json``), ``exporter`` (a ``VONet`` of
any width to ``encoder.onnx`` and ``update.onnx``), ``classic`` (the training-free model, built with ``onnx``
alone) and ``bench`` (onnxruntime timings).
"""
