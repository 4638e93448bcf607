"""Shared test configuration.

Hypothesis draws new examples on every run, which is what finds bugs locally; CI (``CI=true``)
uses a derandomised profile so that a landing is judged on the same examples every time.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _no_rerun_viewer(monkeypatch):
    """``render_mode="human"`` (``gibbs_marl.raster.HumanStream``) spawns a Rerun viewer; in tests
    (check_env tries every declared render mode) its frames are written to the null device instead."""
    import gibbs_marl.raster

    monkeypatch.setattr(gibbs_marl.raster, "spawn_viewer", lambda rec: rec.save(os.devnull))
