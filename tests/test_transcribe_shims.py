"""The old module paths of the transcriptions are deprecated aliases of robmpc.transcription."""

from __future__ import annotations

import importlib
import sys

import pytest

import robmpc
import robmpc.transcription as transcription


@pytest.mark.parametrize(
    ("old", "names"),
    [
        ("robmpc.transcribe", ["Transcription", "merge_opposite_rows", "transcribe"]),
        ("robmpc.sl_transcribe", ["CondensedLinearizedQP", "LinearizedQP", "PatternBuilder"]),
        ("robmpc.cvxpy_export", ["CvxpyOCP", "to_cvxpy"]),
    ],
)
def test_old_module_warns_and_reexports_the_same_objects(
    old: str, names: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # importing the submodule rebinds the attribute of the package (robmpc.transcribe is
    # also the function): restore it, and import afresh so that the warning is raised
    attr = old.split(".")[1]
    if hasattr(robmpc, attr):
        monkeypatch.setattr(robmpc, attr, getattr(robmpc, attr))
    monkeypatch.delitem(sys.modules, old, raising=False)
    with pytest.warns(DeprecationWarning, match=rf"{old} is deprecated.*robmpc\.transcription"):
        mod = importlib.import_module(old)
    assert sorted(mod.__all__) == sorted(names)
    for name in names:
        assert getattr(mod, name) is getattr(transcription, name)
