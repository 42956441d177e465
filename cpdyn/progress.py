"""Progress bars that show where the user is looking.

``progress`` is ``False`` (none), ``True``/``"auto"`` (tqdm.auto: a widget in JupyterLab, text in a
terminal) or ``"console"``: text bars on the process's real stderr, which is how a notebook run by
papermill under ``dvc repro`` shows its epochs and batches on the command line.
"""

from __future__ import annotations

import sys

from tqdm import tqdm as text_tqdm
from tqdm.auto import tqdm as auto_tqdm


def bar(iterable=None, progress=True, **kwargs):
    if progress == "console":
        return text_tqdm(iterable, file=sys.__stderr__, dynamic_ncols=True, mininterval=1.0, **kwargs)
    return auto_tqdm(iterable, disable=not progress, **kwargs)
