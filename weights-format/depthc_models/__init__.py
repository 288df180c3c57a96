"""depthc_models: the PyTorch side of the networks depthc runs.

* reference modules of every network (``nets`` — NCNN / NCNN-conf / PNCNN, ``penet`` — ENet / PENet,
  ``nnnet``, ``eirnet``, ``m2g``, ``dav2``, ``hfd``, ``refine`` — CSPN++ / NLSPN, ``ipbasic``),
  written from the published math and loading the authors' state-dict names;
* their losses (``losses``, ``m2g_losses``, ``hfd_losses``) and seeded initialisation
  (``seeded_state``);
* checkpoints (``checkpoints``: reading and recognising them; ``convert``: a checkpoint to a depthc
  model file) and the model-file / fixture writers of ``depthc_models.files``;
* training: ``data`` (datasets), ``recipes`` (each paper's recipe), ``train`` (the trainer,
  ``python3 -m depthc_models.train --list``).

``pip install ./weights-format`` installs it beside the exporter ``depthc_torch``.
"""


def load_checkpoint(path, map_location="cpu"):
    """``(module in eval mode, recipe)`` from a trainer checkpoint (``DIR/checkpoint.pt``)."""
    from .train import load_checkpoint as _load

    return _load(path, map_location=map_location)
