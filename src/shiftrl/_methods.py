"""The names of the main methods and of the recommended one; use them as ``shiftrl.transfer.MAIN_METHODS`` and
``shiftrl.transfer.RECOMMENDED``.

They live apart from :mod:`shiftrl.transfer`, which imports torch (about 3 s), because the command line builds
its ``--methods`` help and defaults from them when it is imported, and ``shiftrl --help`` should not wait for
torch. ``tests/test_cli.py`` checks that every name here is registered in ``shiftrl.transfer.METHODS``.
"""

from __future__ import annotations

__all__ = ["MAIN_METHODS", "RECOMMENDED"]

RECOMMENDED = "ours-auto"
"""The method this project recommends, chosen by the rule of docs/method.md ("The recommended method: the rule that
chooses it") on every benchmark's development tasks: ``shiftrl report docs/runs/recommended`` applies the rule to
the committed records (docs/results.md, "The recommended method"). Changing it is this one line."""

MAIN_METHODS: tuple[str, ...] = tuple(dict.fromkeys(("source", "target", "darc", "ours", "h2o", "bc", RECOMMENDED)))
"""The methods ``shiftrl methods`` and every run verb's ``--methods`` help name (at most 7): the paper's
comparison — source, target, darc and ours as printed — the added published baseline h2o, the free baseline bc
(behaviour cloning of the source data: what a user has from the source data alone), then :data:`RECOMMENDED`
(once, whatever it is)."""
