"""The networks in PyTorch with the reference's module and parameter names.

Modules: ``sphereconv`` (the spherical stem and its index table), ``onnx_ops`` (the stem gather with its
hand-written ONNX symbolic), ``encoder`` (DAS-Feat), ``update`` (the update operator) and ``checkpoint`` (``VONet``,
the reference's state dict, and random models for tests).
"""
