"""dvo360's learned networks in PyTorch, their export to ONNX, and their training.

Subpackages: ``nets`` (the networks: the spherical stem, DAS-Feat, the update operator and the reference's state
dict), ``reference`` (numpy twins of what the runtime computes around the networks: correlation and edge
bookkeeping), ``to_onnx`` (the ONNX contract and ``model.json``, the exporter, the training-free classic model and
timings), ``fixtures`` (the runtime's parity fixtures, ``python -m export.fixtures``) and ``train``. ``python -m
export`` exports official checkpoints and random models. Importing the package imports nothing heavy.
"""
