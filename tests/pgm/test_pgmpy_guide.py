"""The README's "Coming from pgmpy" example runs and prints what its comments say."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def test_the_coming_from_pgmpy_example_runs():
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Coming from pgmpy") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), {})
    lines = out.getvalue().splitlines()
    assert lines[1].split() == ["no", "attack", "0.961538"]
    assert "{'B': 0, 'C': 0}" in lines
    assert "(A ⟂ C | B)" in lines
    assert lines[-1] == "[('A', 'B', 'C')] 0.99624"
