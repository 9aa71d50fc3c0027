"""The README's "From Python" example runs as written (its results folder moved to a temporary one)."""

import os
import re


def test_the_readmes_python_example_runs(root, tmp_path):
    text = (root / "README.md").read_text()
    section = text[text.index("## From Python") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert "csa.evaluate" in code and "gymnasium.make" in code
    code = code.replace('"/tmp/py-results"', repr(str(tmp_path)))
    cwd = os.getcwd()
    os.chdir(root)
    try:
        exec(compile(code, "README.md", "exec"), {})
    finally:
        os.chdir(cwd)
    assert (tmp_path / "stack-residual" / "quick" / "summary.json").is_file()
