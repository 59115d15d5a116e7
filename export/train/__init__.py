"""Training of the DAS-Feat encoders and the update operator on sequences from dvo360's own renderer.

``python -m export.train --out runs/small`` trains (see ``export/train/README.md``); the modules are:

- ``geometry``: the spherical camera model and SE(3) in PyTorch (differentiable, any float dtype);
- ``ba``: a differentiable ODBA step with the runtime's residual, mask, damping and clamps;
- ``corr``: patchify and the 882-d two-level correlation with a memory-light backward pass;
- ``data``: clips of rendered sequences (frames, inverse range, poses);
- ``model``: the unrolled patch graph, the update loop and the losses;
- ``loop``: optimiser, checkpoints, logging and the command line.
"""
