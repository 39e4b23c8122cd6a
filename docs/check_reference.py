"""Check a built site against the public packages: every name of every public package's ``__all__`` has
documentation and an entry in the reference.

    python docs/check_reference.py docs/_build/html

Exits with 1 and lists the names that are missing. Run by CI after the strict build, which already fails
on a public name without a docstring; this also catches a name that the build left out for any reason.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from movo_reference import PACKAGES, documentation, public_names  # noqa: E402


def missing(site: Path) -> list[str]:
    """The public names without documentation or without an entry (``id="movo.pkg.Name"``) in ``site``."""
    problems = []
    for package in PACKAGES:
        page = site / "reference" / f"{package.split('.', 1)[1]}.html"
        html = page.read_text(encoding="utf-8") if page.is_file() else ""
        if not html:
            problems.append(f"{page}: no reference page for {package}")
        for name in public_names(package):
            full = f"{package}.{name}"
            if documentation(package, name) is None:
                problems.append(f"{full}: no docstring")
            elif f'id="{full}"' not in html:
                problems.append(f"{full}: no entry in {page}")
    return problems


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    problems = missing(Path(argv[0]))
    for problem in problems:
        print(problem, file=sys.stderr)
    count = sum(len(public_names(p)) for p in PACKAGES)
    if problems:
        print(f"{len(problems)} of {count} public names are not documented in the reference", file=sys.stderr)
        return 1
    print(f"all {count} public names of {', '.join(PACKAGES)} are documented in the reference")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
