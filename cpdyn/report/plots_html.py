"""An HTML template for ``dvc plots show/diff`` that opens offline.

DVC's default page loads Vega, Vega-Lite and vega-embed from a CDN. This template inlines them
instead (bundled by the pinned ``vl-convert-python``), so the page renders without network:

    python -m cpdyn.report.plots_html .dvc/plots/offline.html      # make setup does this
    dvc plots diff exp-a exp-b -o plots/                      # .dvc/config: plots.html_template
"""

from __future__ import annotations

import sys
from pathlib import Path

from cpdyn.atomic import write_text

PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>cpdyn · DVC plots</title>
<script>{bundle}</script>
<style>
  body {{ font: 14px system-ui, sans-serif; margin: 16px; }}
  table {{ border-spacing: 15px; }}
</style>
</head>
<body>
{{plot_divs}}
</body>
</html>
"""


def offline_template() -> str:
    import vl_convert

    bundle = vl_convert.javascript_bundle().replace("</script", "<\\/script")
    return PAGE.format(bundle=bundle)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else ".dvc/plots/offline.html")
    write_text(out, offline_template())
    print(f"wrote {out} (Vega, Vega-Lite and vega-embed inline)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
