"""dvo360's learned networks in PyTorch and their export to ONNX.

Modules: ``sphereconv`` (the spherical stem and its index table), ``encoder`` (DAS-Feat), ``update`` (the update
operator), ``checkpoint`` (the reference's state dict), ``graph`` (edge bookkeeping), ``onnx_ops`` (hand-written
ONNX symbolics), ``contract`` (graph interface and ``model.json``), ``onnx_export`` and ``classic`` (a
training-free model built with ``onnx`` alone). Importing the package imports nothing heavy.
"""
