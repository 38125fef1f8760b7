"""The installed releases against the tested ranges (``nsjax.versions``) and the host envs'
extras (``envs.require``): one line naming the package, the range and the pip command, exit 2."""

import importlib.metadata

import pytest

import envs
from nsjax import versions
from nsjax.cli import train as train_cli

pytestmark = pytest.mark.skipif(
    versions.requirements() is None, reason="nsjax is not installed (run from a checkout)"
)


def _faked(fakes):
    real = versions._installed
    return lambda name: fakes[name] if name in fakes else real(name)


def test_this_install_is_in_range():
    assert versions.problem() is None


def test_a_release_past_the_tested_range_names_the_package_range_and_pip_command():
    reqs = {r.name: r for r in versions.requirements()}
    assert "<" in str(reqs["mujoco-mjx"].specifier)  # bounded above: its internals are read
    line = versions.problem(version_of=_faked({"mujoco-mjx": "99.0.0"}))
    assert line is not None and "\n" not in line
    spec = versions._range(reqs["mujoco-mjx"])
    assert spec.startswith(">=") and "<" in spec
    assert f"mujoco-mjx 99.0.0 is installed (tested: {spec})" in line
    # the packages that move together are named together in the command
    command = line.split("mend it with: ")[1]
    assert command.startswith("pip install ")
    for name in ("mujoco", "mujoco-core", "mujoco-mjx"):
        assert f"'{name}{versions._range(reqs[name])}'" in command
    assert "jax" not in command


def test_an_old_jax_and_a_missing_package_are_both_named():
    line = versions.problem(version_of=_faked({"jaxlib": "0.4.30", "optax": None}))
    assert "jaxlib 0.4.30 is installed" in line
    assert "optax is not installed" in line
    command = line.split("mend it with: ")[1]
    assert "'jax>=" in command and "'jaxlib>=" in command and "'optax>=" in command


def test_train_exits_2_in_one_line_before_anything_is_written(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(versions, "_installed", _faked({"mujoco": "4.0.1"}))
    out = tmp_path / "run"
    assert train_cli.main(["--env", "maze", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: nsjax: mujoco 4.0.1 is installed")
    assert "pip install" in err[0]
    assert not out.exists()


def test_a_host_env_without_its_extra_is_one_line_naming_the_extra(monkeypatch, capsys, tmp_path):
    real = importlib.metadata.distribution

    def distribution(name):
        if name == "box2d":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", distribution)
    with pytest.raises(envs.MissingExtra, match=r"\[walker\] extra"):
        envs.make("walker")
    envs.require("maze")  # the base install's envs need no extra
    out = tmp_path / "run"
    assert train_cli.main(["--env", "walker", "--procs", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install -e '.[walker]'" in err[0], err
    assert not out.exists()
