"""Headless Chromium as a reader: opens report pages from disk and says what did not load.

Used by the end-to-end test; not part of the cpdyn package (a user's reports need no browser).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

PROBE = """<!DOCTYPE html><html><body><pre id="out"></pre><script>
const pages = %s;
const results = {};
let i = 0;
function next() {
  if (i >= pages.length) {
    document.getElementById("out").textContent = "RESULTS" + JSON.stringify(results) + "END";
    return;
  }
  const url = pages[i++];
  const frame = document.createElement("iframe");
  frame.style.width = "1280px"; frame.style.height = "900px";
  frame.onload = () => setTimeout(() => {
    try {
      const doc = frame.contentDocument;
      const images = [...doc.images];
      results[url] = {
        images: images.length,
        unloaded_images: images.filter(im => !(im.complete && im.naturalWidth > 0)).length,
        links: [...doc.querySelectorAll("a[href]")].map(a => a.getAttribute("href")),
        charts: doc.querySelectorAll("canvas, svg.marks").length,
        error_text: (doc.body.innerText.match(/.{0,80}(Traceback|Error|Exception|Warning).{0,80}/) || [null])[0],
        title: doc.title,
      };
    } catch (e) { results[url] = {exception: String(e)}; }
    frame.remove(); next();
  }, 500);
  frame.src = url; document.body.appendChild(frame);
}
window.onload = next;
</script></body></html>"""


def find_chromium() -> str | None:
    import shutil

    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def _chromium(binary: str, profile: Path, *args: str, timeout: int = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            binary,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-extensions",
            "--no-first-run",
            "--allow-file-access-from-files",
            f"--user-data-dir={profile}",
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def check_pages_in_browser(
    pages: list[str | Path], screenshot_dir: str | Path | None = None, binary: str | None = None
) -> dict[str, dict]:
    """Open every page in headless Chromium from disk; per page (keyed by its path): how many images,
    how many did not load (naturalWidth 0), how many Vega charts drew, the relative links that
    point at no file, and any visible error text. With ``screenshot_dir``, also a screenshot of
    each page (named after its folder and file)."""
    import tempfile
    from urllib.parse import unquote, urlparse

    binary = binary or find_chromium()
    if binary is None:
        raise FileNotFoundError(
            "no Chromium found: install Debian's package (apt-get install chromium), or run 'make browser'"
        )
    pages = [Path(p).resolve() for p in pages]
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "probe.html"
        probe.write_text(PROBE % json.dumps([p.as_uri() for p in pages]))
        run = _chromium(binary, Path(tmp) / "profile", "--virtual-time-budget=60000", "--dump-dom", probe.as_uri())
        text = run.stdout
        if "RESULTS" not in text:
            raise RuntimeError(f"Chromium did not finish the probe page: {run.stderr[-2000:]}")
        raw = json.loads(
            text[text.index("RESULTS") + 7 : text.index("END", text.index("RESULTS"))]
            .replace("&quot;", '"')
            .replace("&amp;", "&")
            .replace("&lt;", "<")
            .replace("&gt;", ">")
        )
        results = {}
        for page in pages:
            r = raw.get(page.as_uri(), {"exception": "not visited"})
            broken = []
            for href in r.get("links", []):
                parsed = urlparse(href)
                if parsed.scheme in ("http", "https", "mailto") or href.startswith("#"):
                    continue
                target = Path(unquote(parsed.path)) if parsed.scheme == "file" else (page.parent / unquote(parsed.path))
                if parsed.path and not target.exists():
                    broken.append(href)
            r["broken_links"] = broken
            results[str(page)] = r
            if screenshot_dir is not None:
                Path(screenshot_dir).mkdir(parents=True, exist_ok=True)
                _chromium(
                    binary,
                    Path(tmp) / "profile",
                    "--hide-scrollbars",
                    "--window-size=1280,6000",
                    f"--screenshot={Path(screenshot_dir).resolve() / (page.parent.name + '_' + page.stem + '.png')}",
                    page.as_uri(),
                )
        return results
