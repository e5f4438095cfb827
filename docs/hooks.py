"""MkDocs hooks: files of the repository that the pages link to (the committed plots under
benchmarks/results/, examples/*.c) are copied into the site under ``repo/``, and the
links rewritten to them, so the site shows what the pages show on GitHub; any other
link that leads nowhere fails ``mkdocs build --strict`` (mkdocs.yml: not_found: warn)."""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File

_LINK = re.compile(r"\]\((\.\./[^)\s#]+)")


def _targets(docs: Path) -> dict[str, Path]:
    """Every ``../path`` a page links to that exists in the repository: {link: file}."""
    out = {}
    for page in docs.glob("*.md"):
        for link in _LINK.findall(page.read_text(encoding="utf-8")):
            target = (docs / link).resolve()
            if target.is_file():
                out[link] = target
    return out


def on_files(files, config):
    docs = Path(config["docs_dir"]).resolve()
    root = docs.parent
    for target in sorted(set(_targets(docs).values())):
        uri = "repo/" + target.relative_to(root).as_posix()
        if files.get_file_from_path(uri) is None:
            files.append(File.generated(config, uri, abs_src_path=str(target)))
    return files


def on_page_markdown(markdown, page, config, files):
    docs = Path(config["docs_dir"]).resolve()
    root = docs.parent

    def rewrite(match: re.Match) -> str:
        link = match.group(1)
        target = (docs / Path(page.file.src_uri).parent / link).resolve()
        if not target.is_file():
            return match.group(0)  # left as it is: the link check reports it
        depth = len(Path(page.file.src_uri).parent.parts)
        return "](" + "../" * depth + "repo/" + target.relative_to(root).as_posix()

    return _LINK.sub(rewrite, markdown)
