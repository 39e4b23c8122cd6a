"""Sphinx configuration of movo's documentation: the guide (the Markdown pages of docs/) and the API
reference (docs/reference/, one page per public package, generated from the docstrings).

Build (``pip install -e ".[docs]"``)::

    python -m sphinx -W --keep-going -n -b html docs docs/_build/html

``-W -n`` (what CI runs) turn every warning into an error: a cross-reference that resolves to nothing, a
public name without a docstring, a page outside the navigation. Nothing is fetched from the network:
there is no intersphinx, so references to torch, NumPy, Lightning... are left unlinked (ignored below).
"""

from __future__ import annotations

import sys
from pathlib import Path

docs = Path(__file__).resolve().parent
sys.path.insert(0, str(docs / "_ext"))
sys.path.insert(0, str(docs.parent))  # the checkout's movo, also when it is not installed

import movo  # noqa: E402

project = "movo"
author = "movo developers"
copyright = "movo developers"  # noqa: A001
release = movo.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",  # the docstrings' Google-style Args/Returns/Raises sections
    "sphinx.ext.mathjax",
    "myst_parser",  # the guide's pages are Markdown
    "movo_reference",  # docs/_ext/movo_reference.py: the `movo-package` directive
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "**/.ipynb_checkpoints"]
# The guide's catch-all ``*`` matches nothing until a page is added beyond the listed ones.
suppress_warnings = ["toc.empty_glob"]

# The guide's headings are linked to as `page.md#heading` (GitHub's anchors): MyST makes the same ones.
myst_heading_anchors = 4

autodoc_member_order = "bysource"
autodoc_typehints = "signature"
# An override without its own docstring (``train_dataloader``) is not shown with Lightning's text.
autodoc_inherit_docstrings = False
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
# Attribute types are in the class signature already (and napoleon mis-splits `tuple[float, ...]`).
napoleon_attr_annotations = False

# Every reference must resolve (nitpicky, -n) except those into other projects, which would need their
# inventories downloaded (intersphinx) at build time.
nitpicky = True
_OTHER_PROJECTS = (
    r"(torch|numpy|np|lightning|pytorch_lightning|kornia|matplotlib|jsonargparse|PIL|cv2|tqdm|yaml"
    r"|onnx|onnxruntime|rerun|skimage|scipy|collections|os|pathlib|typing|argparse|dataclasses|enum"
    r"|json|concurrent|threading|abc|types)(\..*)?"
)
_BUILTINS = (
    r"(int|float|str|bool|bytes|object|None|list|dict|tuple|set|frozenset|type|slice|Ellipsis"
    r"|Exception|ValueError|TypeError|KeyError|RuntimeError|OSError|FileNotFoundError|Warning|UserWarning"
    r"|ImportError|NotImplementedError|AttributeError|IndexError|TimeoutError|callable|optional"
    r"|Path|Any|Callable|Sequence|Mapping|Iterable|Iterator|Tensor|ndarray|Module|Dataset|Figure"
    r"|LightningModule|LightningDataModule|Trainer|Callback|PathLike|Literal|Self)"
)
# Types of movo's own modules that appear in public signatures but are not public names themselves
# (matched by class name, wherever they live, so that moving a module does not break the build).
_INTERNAL_TYPES = r"movo\..*\.(FolderCalibration|Scene|RenderedFrame|Parameters|FrameSource|FrameReader)"
nitpick_ignore_regex = [
    (r"py:class", _INTERNAL_TYPES),
    (r"py:.*", _OTHER_PROJECTS),
    (r"py:.*", _BUILTINS),
]

html_theme = "furo"  # maintained, no web fonts or scripts from other sites
html_title = f"movo {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
