"""Where the package's data lives: templates/, c_runtime/ and firmware/ (and nothing heavy to
import)."""
from __future__ import annotations

from pathlib import Path


def data_dir(kind: str) -> Path:
    """``templates``, ``c_runtime`` or ``firmware``: inside an installed wheel they are package
    data (nhmpc_codegen/_data/<kind>, mapped there by pyproject.toml); in a checkout (or an
    editable install) they are the top-level directories of the repository."""
    from importlib.resources import files
    installed = files("nhmpc_codegen").joinpath("_data", kind)
    if installed.is_dir():
        return Path(str(installed))
    checkout = Path(__file__).resolve().parents[2] / kind
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"nhmpc_codegen: {kind}/ is neither package data nor in a checkout")
