"""The dashboard's files work air-gapped: every asset is local, nothing is fetched from another host."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

WEB = Path(__file__).resolve().parents[2] / "web"
UPLOT = WEB / "vendor" / "uplot"
TEXT_SUFFIXES = {".html", ".js", ".css", ".json", ".svg", ".txt", ".md"}
LOCAL_HOSTS = ("127.0.0.1", "localhost")


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if name in ("src", "href") and value:
                self.refs.append((tag, value))


def _html_refs() -> list[tuple[str, str]]:
    parser = _Refs()
    parser.feed((WEB / "index.html").read_text(encoding="utf-8"))
    return parser.refs


def _strip_comments(text: str, suffix: str) -> str:
    """Source without comments, where licence banners and credits live."""
    if suffix == ".html":
        return re.sub(r"<!--.*?-->", "", text, flags=re.S)
    if suffix in (".js", ".css"):
        text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        if suffix == ".js":
            # line comments, not the // of a URL scheme inside a string
            text = re.sub(r"(^|[\s;{}(),])//[^\n]*", r"\1", text)
    return text


def _text_files() -> list[Path]:
    """The dashboard's own text files, and uPlot's (vendored bundles of other parts are checked below)."""
    files = [p for p in WEB.rglob("*") if p.is_file() and p.suffix in TEXT_SUFFIXES]
    return sorted(p for p in files if "vendor" not in p.relative_to(WEB).parts or p.is_relative_to(UPLOT))


def test_index_exists():
    assert (WEB / "index.html").is_file()


def test_every_asset_of_index_html_is_local():
    refs = _html_refs()
    assert any(tag == "script" for tag, _ in refs)
    for tag, ref in refs:
        if ref.startswith(("#", "data:")):
            continue
        assert "://" not in ref and not ref.startswith("//"), f"<{tag}> loads {ref} from another host"
        assert (WEB / ref.split("?")[0]).is_file(), f"<{tag}> refers to {ref}, missing under web/"


def test_every_module_import_is_local():
    imports = re.compile(
        r"""(?:^|\s)(?:import|export)\s[^'"]*?from\s+['"]([^'"]+)['"]|import\(\s*['"]([^'"]+)['"]"""
    )
    for js in WEB.rglob("*.js"):
        if "vendor" in js.parts:
            continue
        for m in imports.finditer(js.read_text(encoding="utf-8")):
            spec = m.group(1) or m.group(2)
            assert spec.startswith("."), f"{js.relative_to(WEB)} imports {spec!r}: not a relative path"
            assert (js.parent / spec).resolve().is_file(), f"{js.relative_to(WEB)} imports missing {spec}"


def test_css_urls_are_local():
    for css in WEB.rglob("*.css"):
        for ref in re.findall(
            r"url\(\s*['\"]?([^'\")]+)", _strip_comments(css.read_text(encoding="utf-8"), ".css")
        ):
            if ref.startswith("data:"):
                continue
            assert "://" not in ref, f"{css.relative_to(WEB)} loads {ref}"
            assert (css.parent / ref).resolve().is_file(), f"{css.relative_to(WEB)} refers to missing {ref}"


@pytest.mark.parametrize("path", _text_files(), ids=lambda p: str(p.relative_to(WEB)))
def test_no_external_urls(path: Path):
    text = _strip_comments(path.read_text(encoding="utf-8"), path.suffix)
    for url in re.findall(r"(?:https?:)?//[A-Za-z0-9.-]+\.[A-Za-z]{2,}[^\s'\"`)]*", text):
        assert any(h in url for h in LOCAL_HOSTS), f"{path.relative_to(WEB)} names an external URL: {url}"


def test_uplot_is_vendored_with_licence_and_version():
    for name in ("uPlot.iife.min.js", "uPlot.min.css", "LICENSE", "VERSION"):
        assert (UPLOT / name).is_file(), f"web/vendor/uplot/{name} is missing"
    assert "MIT License" in (UPLOT / "LICENSE").read_text(encoding="utf-8")
    version = (UPLOT / "VERSION").read_text(encoding="utf-8")
    m = re.search(r"\b1\.6\.(\d+)\b", version)
    assert m, f"VERSION names no 1.6.x release: {version!r}"
    banner = (UPLOT / "uPlot.iife.min.js").read_text(encoding="utf-8")[:200]
    assert f"v1.6.{m.group(1)}" in banner, "VERSION does not match the vendored file's banner"


@pytest.mark.parametrize(
    "package", sorted(p for p in (WEB / "vendor").iterdir() if p.is_dir()), ids=lambda p: p.name
)
def test_every_vendored_package_has_its_licence_and_version(package: Path):
    assert (package / "LICENSE").is_file(), f"web/vendor/{package.name} has no LICENSE"
    assert (package / "VERSION").read_text(encoding="utf-8").strip(), f"web/vendor/{package.name}: no VERSION"


def test_no_build_step_needed():
    assert not (WEB / "package.json").exists(), "the dashboard must run as plain files"
    assert not list(WEB.rglob("node_modules"))
