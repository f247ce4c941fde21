"""One source for the C interface: what Python declares (controller.json "interface",
written from nhmpc_codegen/interface.py) is what <name>.h declares.

A C program compiled against <name>.h prints sizeof/offsetof of every struct member and the
value of every status/error macro; cffi's layout of the recorded declarations must match.
This needs only the header (no Ipopt), so it runs on the committed generated/ controllers.
"""
from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import cffi
import pytest

from nhmpc_codegen.emit import interface
from nhmpc_codegen.run.controller import Controller

from test_closed_loop import backend, built  # noqa: F401

ROOT = Path(__file__).resolve().parent.parent
VEHICLES = ("unicycle", "kinematic_car", "one_trailer", "two_trailers")


def c_layout(header: Path, name: str, tmp: Path) -> dict:
    """{'stats.plan_u': offset, 'sizeof stats': size, 'STATUS_OK': 0, ...} from C."""
    NAME = name.upper()
    lines = []
    for struct, fields in (("options", interface.OPTIONS), ("stats", interface.STATS)):
        t = f"{name}_{struct}"
        lines.append(f'printf("sizeof {struct}=%zu\\n", sizeof({t}));')
        lines += [f'printf("{struct}.{f.name}=%zu %zu\\n", offsetof({t}, {f.name}), '
                  f'sizeof((({t} *)0)->{f.name}));' for f in fields]
    for kind, table in (("STATUS", interface.STATUSES), ("ERROR", interface.ERRORS)):
        lines += [f'printf("{kind}_{c.name.upper()}=%d\\n", {NAME}_{kind}_{c.name.upper()});'
                  for c in table]
    src = tmp / "layout.c"
    src.write_text("#include <stddef.h>\n#include <stdio.h>\n"
                   f'#include "{header.name}"\nint main(void)\n{{\n    '
                   + "\n    ".join(lines) + "\n    return 0;\n}\n")
    exe = tmp / "layout"
    subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-I", str(header.parent),
                    str(src), "-o", str(exe)], check=True, capture_output=True, text=True)
    out = {}
    for ln in subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.splitlines():
        key, vals = ln.split("=")
        vals = tuple(int(v) for v in vals.split())
        out[key] = vals if len(vals) > 1 else vals[0]
    return out


def header_members(header: Path, name: str) -> dict:
    """Every member (name, offset, size) of the header's structs, the header parsed by cffi
    after the C preprocessor: catches members that hide in padding, which offsetof cannot."""
    text = subprocess.run(["cc", "-E", "-P", "-std=c99", str(header)], check=True,
                          capture_output=True, text=True).stdout
    ffi = cffi.FFI()
    ffi.cdef(text)
    return {s: [(m, f.offset, ffi.sizeof(f.type)) for m, f in ffi.typeof(f"{name}_{s}").fields]
            for s in ("options", "stats")}


def recorded_members(meta: dict) -> dict:
    ffi = cffi.FFI()
    ffi.cdef(meta["interface"]["cdef"])
    return {s: [(m, f.offset, ffi.sizeof(f.type))
                for m, f in ffi.typeof(f"{meta['name']}_{s}").fields] for s in ("options", "stats")}


def cffi_layout(meta: dict) -> dict:
    name, iface = meta["name"], meta["interface"]
    ffi = cffi.FFI()
    ffi.cdef(iface["cdef"])
    out = {}
    for struct, fields in (("options", interface.OPTIONS), ("stats", interface.STATS)):
        t = f"{name}_{struct}"
        out[f"sizeof {struct}"] = ffi.sizeof(t)
        for f in fields:
            n = interface.length(f, meta["H"], len(meta["states"]), len(meta["inputs"]))
            out[f"{struct}.{f.name}"] = (ffi.offsetof(t, f.name),
                                         ffi.sizeof(f"{f.ctype}[{n}]" if f.dims else f.ctype))
    for code, sname in iface["statuses"].items():
        out[f"STATUS_{sname.upper()}"] = int(code)
    for code, ename in iface["errors"].items():
        out[f"ERROR_{ename.upper()}"] = int(code)
    return out


@pytest.mark.parametrize("name", VEHICLES)
def test_python_declarations_match_the_header(name, tmp_path):
    outdir = ROOT / "generated" / name
    meta = json.loads((outdir / "controller.json").read_text())
    assert c_layout(outdir / f"{name}.h", name, tmp_path) == cffi_layout(meta)
    assert header_members(outdir / f"{name}.h", name) == recorded_members(meta)
    # and the recorded option names are the ones of the struct, in order
    assert list(meta["interface"]["options"]) == [f.name for f in interface.OPTIONS]


def test_field_added_on_the_c_side_only_is_detected(tmp_path):
    """The comparisons above are not vacuous: a member added to <name>_stats in the header
    alone (not in interface.py, hence not in controller.json) is found, both where it shifts
    the offsets and where it hides in alignment padding."""
    src = ROOT / "generated" / "unicycle"
    meta = json.loads((src / "controller.json").read_text())
    header = tmp_path / "unicycle.h"
    text = (src / "unicycle.h").read_text()
    for member, before in (("double extra_time;", "int status;"),      # shifts every offset
                           ("int extra_counter;", "double solve_ms;")):  # fills the padding
        changed, n = re.subn(rf"(\n    ){re.escape(before)}", rf"\1{member}\1{before}", text)
        assert n == 1
        header.write_text(changed)
        assert header_members(header, "unicycle") != recorded_members(meta), member
        if member.startswith("double"):
            assert c_layout(header, "unicycle", tmp_path) != cffi_layout(meta)


def test_status_table_has_no_unused_codes():
    codes = [c.code for c in interface.STATUSES]
    assert codes == sorted(set(codes)) and 6 not in codes      # 6 (no_memory) was never returned
    assert [c.code for c in interface.ERRORS][0] == 0


def test_set_options_and_status_names(built):  # noqa: F811
    with Controller(built("unicycle"), max_time=10.0) as c:
        # the C library's own names for every status agree with the recorded table
        for code, sname in c.status_names.items():
            assert c._ffi.string(getattr(c._lib, "unicycle_status_name")(code)).decode() == sname
        assert c._ffi.string(c._lib.unicycle_status_name(6)).decode() == "unknown"
        c.set_options(max_iter=1)
        assert c.options["max_iter"] == 1 and c.options["max_time"] == 10.0
        u, st = c.solve([0.0, 0.0, 0.0])
        assert st.status == 2 and st.status_name == "max_iter" and (st.fallback or st.anytime)
        with pytest.raises(ValueError, match="invalid_options"):
            c.set_options(tol=-1.0)
        assert c.options["tol"] > 0 and c.options["max_iter"] == 1   # unchanged
        with pytest.raises(TypeError, match="unknown controller option"):
            c.set_options(max_iterations=3)
        c.set_options(max_iter=500)
        assert c.solve([0.0, 0.0, 0.0])[1].status in (0, 1)
        r = repr(st)
        assert "plan_u=<40x2>" in r and "np.float64" not in r and len(r) < 300, r
