"""docs/ENVS.md's Python blocks run as written: the small JAX env trains nowhere here, but it
is built, registered and checked against the env contract as the page says."""

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "ENVS.md"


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
