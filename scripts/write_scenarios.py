"""Write the built-in scenarios with obstacles as scenario files, under ``scenarios/``.

    python scripts/write_scenarios.py [--out DIR]

Each file is the scenario ``swarm eval --scenario NAME`` builds with its defaults (default
agent count, spacing and robot), as an example to start a map of one's own from; a test
(tests/test_scenario_file.py) holds the files to the code that builds them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rlorca import obstacle_scenarios
from rlorca.scenarios import make_scenario

from swarm.scenario_file import scenario_to_toml

ROOT = Path(__file__).resolve().parent.parent


def header(name: str) -> str:
    doc = obstacle_scenarios.__doc__
    start = doc.index(f"* ``{name}``")
    end = doc.find("\n* ", start + 1)
    text = " ".join(doc[start + 2:end if end > 0 else None].split())
    return (f"{text}\n\nWritten by scripts/write_scenarios.py: the built-in `{name}` with its defaults. "
            f"Run it with\n  swarm eval --scenario scenarios/{name}.toml")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "scenarios")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in obstacle_scenarios.OBSTACLE_SCENARIOS:
        path = args.out / f"{name}.toml"
        path.write_text(scenario_to_toml(make_scenario(name), comment=_wrap(header(name))))
        print(path)


def _wrap(text: str, width: int = 88) -> str:
    import textwrap

    return "\n".join(textwrap.fill(p, width) if not p.startswith("  ") else p for p in text.split("\n"))


if __name__ == "__main__":
    main()
