"""Bridges to published pose methods that run in their own environments.

Each module names the public repository files its layout was taken from and the upstream
commit it was checked against (``tests/test_bridges_upstream.py`` re-reads every export
the way that loader does).

* :mod:`.foundationpose` — demo folders out (``poseforge export foundationpose``),
  ``ob_in_cam`` poses back (``poseforge import foundationpose``), and the ``res.yml`` of
  its BOP runners (``poseforge import foundationpose-yml``);
* :mod:`.sam6d`, :mod:`.gigapose`, :mod:`.megapose` — what each BOP loader reads, written
  by :mod:`.bop_method` (``poseforge export bop-method``); their BOP19 CSV is scored
  directly by ``poseforge eval`` or converted with the model's size
  (``poseforge import bop-csv``);
* :mod:`.omni6dpose` — Omni6DPose frames out (``poseforge export omni6dpose``) for
  GenPose++; :mod:`.genpose` — its ``detect_match.pkl`` back (``poseforge import genpose``);
* :mod:`.nocs` — NOCS-style result pickles (``pred_RTs`` sRT, ``pred_scales``) →
  predictions;
* :mod:`.safe_pickle` — the restricted unpickler both pickle formats go through;
* :mod:`.common` — RLE masks, file placement, GT look-ups.
"""
