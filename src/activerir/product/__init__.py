"""The product: an exploration saved as a context file (``.acx``), and the acoustic model it
leaves behind, queried from Python (:func:`activerir.load_context`) or the command line
(``activerir explore``, ``render``, ``acoustic-map``). The top stage: it uses agents, env,
models and acoustics; nothing below imports it."""

from __future__ import annotations

from activerir.product.room import Prediction, RoomAcoustics, load_context

__all__ = ["Prediction", "RoomAcoustics", "load_context"]
