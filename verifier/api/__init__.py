"""twinguard's public Python API, re-exported by the root package :mod:`twinguard` (lazily: ``import
twinguard`` loads none of it). Nothing here is imported eagerly either; the modules:

* :mod:`.verify`   :func:`~.verify.verify` -- one verification, a :class:`~.results.VerifyResult`;
* :mod:`.results`  the frozen result types of a verification (bounds, estimates, schedulers), and
  :meth:`VerifyResult.write <.results.VerifyResult.write>` (``twinguard verify``'s files);
* :mod:`.mission`  :func:`~.mission.fly` and :class:`~.mission.Mission` -- missions flown with typed
  settings, a :class:`~.mission.MissionResult`;
* :mod:`.evaluate` :func:`~.evaluate.evaluate` -- a stored scheduler at a point or over a box.

The command line (:mod:`twinguard.verifier.cli`) calls these for ``verify``, ``monitor`` and
``evaluate``. This layer may import every other package but the command line.
"""
