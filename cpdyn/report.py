"""The study report (``reports/index.html``, the last stage): what ran, with which params and revision.

Small readers over the pipeline's outputs; the summary notebook lays them out.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import nbformat
import pandas as pd
import yaml

STAGE_REPORTS = {"import": "01_import", "segment": "02_segment", "ablation": "03_ablation", "lstm": "04_lstm", "continuous": "05_continuous"}
STAGE_TITLES = {"import": "1 · capture import", "segment": "2 · segmentation", "ablation": "3 · backbone/modality ablation",
                "lstm": "4 · LSTM dynamics", "continuous": "5 · continuous evaluation"}


def stage_timings(reports_dir: str | Path = "reports") -> pd.DataFrame:
    """Wall time of each stage's notebook, from the executed notebooks' papermill metadata."""
    rows = []
    for stage, name in STAGE_REPORTS.items():
        path = Path(reports_dir) / f"{name}.ipynb"
        if not path.is_file():
            continue
        meta = nbformat.read(path, as_version=4).metadata.get("papermill", {})
        rows.append({"stage": STAGE_TITLES[stage], "notebook seconds": round(float(meta.get("duration") or 0.0), 1),
                     "finished": str(meta.get("end_time", ""))[:19].replace("T", " ")})
    table = pd.DataFrame(rows)
    if not table.empty:
        table.loc[len(table)] = {"stage": "total", "notebook seconds": round(table["notebook seconds"].sum(), 1), "finished": ""}
    return table


def _git(args: list[str], cwd: Path) -> str:
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def run_identity(repo: str | Path = ".") -> dict[str, str]:
    """The git commit (and whether the tree had changes), the DVC version and the lock file's
    record of each stage's outputs, at the time the report was made."""
    repo = Path(repo)
    commit = _git(["rev-parse", "--short", "HEAD"], repo) or "(not a git checkout)"
    dirty = _git(["status", "--porcelain", "--untracked-files=no"], repo)
    try:
        import dvc

        dvc_version = dvc.__version__
    except ImportError:  # pragma: no cover
        dvc_version = "?"
    lock = repo / "dvc.lock"
    outs = {}
    if lock.is_file():
        for stage, spec in (yaml.safe_load(lock.read_text()) or {}).get("stages", {}).items():
            outs[stage] = ", ".join(f"{o['path']} {str(o.get('md5', ''))[:8]}" for o in spec.get("outs", []) if str(o["path"]).startswith("build"))
    return {"git commit": commit + (" (with uncommitted changes)" if dirty else ""), "DVC": dvc_version,
            **{f"dvc.lock {s}": v for s, v in outs.items() if v}}


def params_table(params_path: str | Path = "params.yaml") -> pd.DataFrame:
    """Every parameter of the run, one row per key, grouped by stage."""
    params = yaml.safe_load(Path(params_path).read_text()) or {}
    rows = [{"stage": section, "param": key, "value": json.dumps(value) if not isinstance(value, str) else value}
            for section, values in params.items() for key, value in (values or {}).items()]
    return pd.DataFrame(rows).set_index(["stage", "param"])


def dataset_table(videos: pd.DataFrame, split: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per garment: shape, weight, class, drops and frames (and its role in the split)."""
    table = videos.groupby("garment", sort=True).agg(shape=("shape", "first"), grams=("grams", "first"), weight_class=("weight_class", "first"),
                                                     drops=("video_id", "count"), frames=("frames", "sum"))
    if split is not None:
        roles = split.groupby("garment")["split"].agg(lambda s: "test (unseen)" if (s == "test").all() else "train/val")
        table["role (fold 1)"] = roles
    return table


PROBE = """<!DOCTYPE html><html><body><pre id="out"></pre><script>
const pages = %s;
const results = {};
let i = 0;
function next() {
  if (i >= pages.length) { document.getElementById("out").textContent = "RESULTS" + JSON.stringify(results) + "END"; return; }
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
    return subprocess.run([binary, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-extensions",
                           "--no-first-run", "--allow-file-access-from-files", f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=timeout)


def check_pages_in_browser(pages: list[str | Path], screenshot_dir: str | Path | None = None, binary: str | None = None) -> dict[str, dict]:
    """Open every page in headless Chromium from disk; per page (keyed by its path): how many images,
    how many did not load (naturalWidth 0), how many Vega charts drew, the relative links that
    point at no file, and any visible error text. With ``screenshot_dir``, also a screenshot of
    each page (named after its folder and file)."""
    import tempfile
    from urllib.parse import unquote, urlparse

    binary = binary or find_chromium()
    if binary is None:
        raise FileNotFoundError("no Chromium found: install Debian's package (apt-get install chromium), or run 'make browser'")
    pages = [Path(p).resolve() for p in pages]
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "probe.html"
        probe.write_text(PROBE % json.dumps([p.as_uri() for p in pages]))
        run = _chromium(binary, Path(tmp) / "profile", "--virtual-time-budget=60000", "--dump-dom", probe.as_uri())
        text = run.stdout
        if "RESULTS" not in text:
            raise RuntimeError(f"Chromium did not finish the probe page: {run.stderr[-2000:]}")
        raw = json.loads(text[text.index("RESULTS") + 7:text.index("END", text.index("RESULTS"))].replace("&quot;", '"').replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"))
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
                _chromium(binary, Path(tmp) / "profile", "--hide-scrollbars", "--window-size=1280,6000",
                          f"--screenshot={Path(screenshot_dir).resolve() / (page.parent.name + '_' + page.stem + '.png')}", page.as_uri())
        return results
