"""The docs hold: docs/ENVS.md's Python blocks run as written, every relative link of the README
and docs/ resolves, and docs/REFERENCE.md names every key a run writes and its load-policy
example runs."""

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "ENVS.md"
REFERENCE = ROOT / "docs" / "REFERENCE.md"
#: every page a reader reaches: the README, docs/ and its notebook
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def test_the_envs_page_code_runs():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) >= 2
    import envs

    namespace: dict = {}
    try:
        for block in blocks:
            exec(compile(block, str(DOC), "exec"), namespace)  # noqa: S102
        env = envs.make("push")
        assert env.unwrapped.has_success and env.episode_length == 50
    finally:
        envs._REGISTRY.pop("push", None)  # the page registers it: not for the other tests


def relative_links(text: str) -> list[str]:
    """The targets of a page's markdown links and images that are paths (no URL, no anchor of
    the page itself), outside code blocks and code spans; an anchor is cut off."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    targets = re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", text)
    return [t.split("#")[0] for t in targets if not re.match(r"[a-z]+:|#", t)]


def test_every_relative_link_of_the_docs_resolves():
    assert len(PAGES) > 10 and (ROOT / "docs" / "notes") in {p.parent for p in PAGES}
    broken = [
        f"{page.relative_to(ROOT)}: {target}"
        for page in PAGES
        for target in relative_links(page.read_text())
        if not (page.parent / target).exists()
    ]
    assert broken == []
    assert relative_links("[a](x.md#y) ![b](../f.png) [c](https://e.org) [d](#z) `[e](no.md)`") == [
        "x.md",
        "../f.png",
    ]


def named(key: str) -> bool:
    """Whether docs/REFERENCE.md names ``key`` as code."""
    return f"`{key}`" in REFERENCE.read_text()


def summary_keys(summary: dict) -> set[str]:
    """The keys of a summary.json: its own, each seed's, each policy's and the provenance's."""
    keys = set(summary)
    for part in ("seeds", "policy_info"):
        keys |= {k for entry in summary[part] for k in entry}
    prov = summary.get("provenance", {})
    return keys | set(prov) | set(prov.get("machine", {}))


def assert_the_reference_names_every_key_of(run: Path) -> None:
    rows = (run / "metrics.jsonl").read_text().splitlines()
    metric_keys = {k for line in rows for k in json.loads(line)}
    keys = metric_keys | summary_keys(json.loads((run / "summary.json").read_text()))
    assert {"eval_return", "seeds", "provenance"} <= keys
    assert sorted(k for k in keys if not named(k)) == []
    versions = json.loads((run / "summary.json").read_text())["provenance"]["versions"]
    assert all(name in REFERENCE.read_text() for name in versions)


def test_the_reference_names_every_key_an_lstm_run_writes(tiny_run):
    assert_the_reference_names_every_key_of(tiny_run)


def test_the_reference_names_every_key_an_archive_run_writes(tiny_ae_run):
    """The archive's metrics and policy_info entries, phase and precision included."""
    assert_the_reference_names_every_key_of(tiny_ae_run)


@pytest.mark.slow  # two traces of a step (no compile): about 10 s
def test_the_reference_names_the_metrics_of_every_mode_and_option():
    """The metrics of kNN, and of ``both`` with every option that adds one (bfloat16 scoring,
    alpha's mixed fitness, moved evaluation starts), from the step's shapes alone."""
    import dataclasses

    import jax

    from nsjax import config
    from nsjax.trainer import make_train

    for novelty, extra in (("knn", {}), ("both", {"eval_start_noise": 1e-4, "policies": 2})):
        cfg = config.RunConfig.for_env(
            "open-maze", novelty=novelty, n_envs=2, n_steps=32, iterations=2, **extra
        )
        options = {"archive_precision": "bfloat16", "alpha_fitness": "mixed", "window": 8}
        cfg = dataclasses.replace(cfg, archive=dataclasses.replace(cfg.archive, **options))
        trainer = make_train(cfg, config.make_env(cfg))
        key = jax.random.key(0)
        state = jax.eval_shape(trainer.init, key)
        _, info = jax.eval_shape(lambda s, k, t=trainer: t.run_chunk(s, k, 1), state, key)
        assert sorted(k for k in info.metrics if not named(k)) == []


@pytest.mark.slow  # the env's step compiles: about 10 s
def test_the_reference_policy_example_runs(tiny_ae_run, monkeypatch, capsys):
    """The load-policy example rolls out and renders each policy of an archive run (the render
    recorded, not drawn: tests/test_plots.py renders)."""
    from nsjax.analysis import plots

    frames = []
    monkeypatch.setattr(plots, "render_gif", lambda model, qpos, path: frames.append(qpos.shape))
    (block,) = re.findall(r"```python\n(.*?)```", REFERENCE.read_text(), re.S)
    assert '"runs/<run>"' in block
    code = block.replace('"runs/<run>"', repr(str(tiny_ae_run)))
    exec(compile(code, str(REFERENCE), "exec"), {})  # noqa: S102
    out = capsys.readouterr().out
    assert re.findall(r"policy (\d): return", out) == ["0", "1"]
    assert len(frames) == 2 and all(len(shape) == 2 and shape[0] >= 2 for shape in frames)


class _Parser(Exception):
    """Raised with the parser a CLI built, before it parses anything."""


def _flags(parse_args, monkeypatch) -> set[str]:
    """The option strings of the parser that ``parse_args`` builds (nothing parsed, no help
    formatted: the per-env defaults are read only for --help)."""
    import argparse

    def grab(self, *a, **k):
        raise _Parser(self)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", grab)
    try:
        parse_args([])
    except _Parser as e:
        return set(e.args[0]._option_string_actions)
    raise AssertionError("the CLI parsed without argparse")


def test_every_flag_module_and_path_the_docs_name_exists(monkeypatch):
    """Each ``--flag`` on a line of the docs that runs train.py, eval.py or the reproduction
    command is one of that command's; each ``nsjax.x.y`` module and each ``nsjax/...`` or
    ``envs/...`` path the docs name in backticks exists."""
    import re

    from nsjax.cli import evaluate, reproduce, train

    known = {
        "train.py": _flags(train.parse_args, monkeypatch),
        "eval.py": _flags(evaluate.parse_args, monkeypatch),
        "nsjax.reproduce": _flags(reproduce.parse_args, monkeypatch),
    }
    root = Path(__file__).resolve().parents[1]
    docs = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    bad = []
    for doc in docs:
        fenced = False
        for n, line in enumerate(doc.read_text().splitlines(), 1):
            if line.lstrip().startswith("```"):
                fenced = not fenced
                continue
            # the command lines: a fenced block's, or an inline code span's
            spans = [line] if fenced else re.findall(r"`([^`]+)`", line)
            for span in spans:
                for cmd, flags in known.items():
                    for m in re.finditer(rf"(?<![\w/.-]){re.escape(cmd)}(?![\w-])", span):
                        # this command's flags, up to the next command, pipe or comment
                        tail = re.split(r"&&|\||#|;|\bpython\b", span[m.end() :])[0]
                        for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", tail):
                            if flag not in flags:
                                bad.append(f"{doc.name}:{n}: {cmd} {flag}")
            for mod in re.findall(r"`(nsjax(?:\.[a-z_0-9]+)+)", line):
                parts = mod.split(".")
                found = any(
                    k == len(parts) or hasattr(_module(".".join(parts[:k])), parts[k])
                    for k in range(len(parts), 0, -1)
                    if _is_module(".".join(parts[:k]))
                )
                if not found:
                    bad.append(f"{doc.name}:{n}: module {mod}")
            for path in re.findall(r"`((?:nsjax|envs|tests|benchmarks)/[\w/.-]+\.py)", line):
                if not (root / path).is_file():
                    bad.append(f"{doc.name}:{n}: path {path}")
    assert not bad, "\n".join(bad)


def _is_module(name: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:
        return False


def _module(name: str):
    import importlib

    return importlib.import_module(name)
