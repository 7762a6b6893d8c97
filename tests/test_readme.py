"""The README's library examples run as written, on the tests' tiny config and in a temporary
folder, so a renamed function, argument or metric breaks here before it breaks a reader."""

import os
import re

import beag_jax
from tests.test_train import tiny

README = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "README.md")


def _library_examples() -> list[str]:
    text = open(README).read()
    section = text.split("\n## Use as a library\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_readme_library_examples_run_as_written(tmp_path, monkeypatch, capsys):
    from beag_jax.run import train_run

    train_example, load_example = _library_examples()
    # The examples' preset, shrunk: the first example imports get_preset from beag_jax.
    monkeypatch.setattr(beag_jax, "get_preset", lambda preset, env_name, env: tiny())
    names: dict = {}
    exec(train_example, names)
    success = names["metrics"]["eval/success"]
    assert success.shape[0] == 4 and success.ndim == 2, success.shape
    assert capsys.readouterr().out.strip().startswith("[")  # the example's print

    monkeypatch.chdir(tmp_path)
    train_run(tiny(), "runs/quick", seeds=[0, 1], progress=False)
    exec(load_example, names)
    out = names["out"]
    assert out["success"].shape == (2, 2)
    assert out["trajectory"].shape[0] == 2 and out["trajectory"].shape[2:] == (2, 2)
    assert names["run"].state.buffer is None  # the example's claim: replay left on disk
