"""The detectors ``attacks`` ships in ``attacks/checkpoints``, registered in :mod:`agents.registry` as kinds
``"detector"`` and ``"pair-detector"``, with their loaders (:func:`attacks.detector.load_detector_ref`,
:func:`attacks.pair_detector.load_pair_detector_ref`), through which :func:`agents.models.load_model` reads them.

``agents`` may not import ``attacks`` (the rooms import one way), so the registry learns of this package's files
here, when ``attacks`` is imported (its ``__init__`` imports this module first). Torch-free.
"""

from __future__ import annotations

from agents.registry import STANDARD, ModelKind, register_kind

from .settings import ADVERSARY_KIND

#: The registry's kind of the vulnerability detector's files.
DETECTOR_KIND = ModelKind("detector", "attacks", ".pt", {
    (8, STANDARD): "cc13432b3a9583f16bbf3a032ba5d3273cf9cf8890dd098155a69249dd240159",
    (16, STANDARD): "329755d873e77b5a5f7a2524779d0763baa2db2efcf4b3d627f0658ef848048b",
    (28, STANDARD): "0c20f71b07b2967b3580591258601cd6ff6d8cd4ecfd67dad9f32f33ceb21f66",
}, "attacks.detector:load_detector_ref")

#: The registry's kind of the pair detector's files (:mod:`attacks.pair_detector`).
PAIR_DETECTOR_KIND = ModelKind("pair-detector", "attacks", ".pt", {
    (28, STANDARD): "09e5c40c9053b8c1ebaecb033ec90f88693601d5efcb61bde3843ac05130b442",
}, "attacks.pair_detector:load_pair_detector_ref")

#: The registry's kind of the learned adversary's files (:mod:`attacks.adversary`).
ADVERSARY_MODEL_KIND = ModelKind(ADVERSARY_KIND, "attacks", ".pt", {
    (28, STANDARD): "077aff8f1245aac2352d007bb5d15d3077e40c5ebf4aed68561b79223c9a12c6",
}, "attacks.adversary:load_adversary_ref")

register_kind(DETECTOR_KIND)
register_kind(PAIR_DETECTOR_KIND)
register_kind(ADVERSARY_MODEL_KIND)

__all__ = ["ADVERSARY_MODEL_KIND", "DETECTOR_KIND", "PAIR_DETECTOR_KIND"]
