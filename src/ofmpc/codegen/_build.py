"""Write, compile and load the generated C: :func:`export_c`, :func:`compile`."""

from __future__ import annotations

import ctypes
import functools
import os
import shutil
import subprocess
import tempfile
import uuid
import weakref
from pathlib import Path
from typing import Any

from ..exceptions import OFMPCError
from ._emit import check_prefix, render
from ._extract import extract, preview_vector

#: The flags the generated code is built with (and must compile warning-free with).
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")


class CompilerNotFound(OFMPCError, RuntimeError):
    """No C compiler was found to build the generated code."""


INSTALL_HINT = ("a C99 compiler is needed to build the generated code: install gcc "
                "(Debian/Ubuntu: apt-get install gcc; macOS: xcode-select --install) or "
                "set CC to the compiler's path")


def find_compiler(cc: str | None = None) -> str:
    """The C compiler to use: ``cc``, else ``$CC``, else ``gcc``, else ``cc``.

    Raises
    ------
    CompilerNotFound
        None of them is on the PATH; the message says what to install.
    """
    candidates = [cc] if cc else [c for c in (os.environ.get("CC"), "gcc", "cc") if c]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise CompilerNotFound(f"cc: no C compiler found (tried {candidates}); {INSTALL_HINT}")


def export_c(mpc: Any, directory: str | os.PathLike[str], prefix: str = "ofmpc",
             real: str = "double", *, max_iter: int | None = None) -> tuple[Path, Path]:
    """Write ``mpc``'s step as a self-contained C99 pair ``PREFIX.h``, ``PREFIX.c``.

    Parameters
    ----------
    mpc
        An :class:`~ofmpc.MPC` (ARX model, incremental form, constant reference; see the
        README section "Code generation (C99)" for what is not generated).
    directory
        Where to write the files (created if missing).
    prefix
        The prefix of every public C name (``PREFIX_step``, ``PREFIX_state``, ...).
    real
        ``"double"`` (the Python controller's arithmetic) or ``"float"``.
    max_iter
        The QP's iteration cap (active-set changes per step); default
        ``max(50, 3 (2 nz + 2 m))``.

    Returns
    -------
    tuple of Path
        The header and the source written.

    Raises
    ------
    ConfigurationError
        A configuration the generator does not support (the message names it), or a bad
        ``prefix``, ``real`` or ``max_iter``.
    """
    header, source = render(extract(mpc), check_prefix(prefix), real, max_iter)
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    h_path, c_path = out / f"{prefix}.h", out / f"{prefix}.c"
    h_path.write_text(header)
    c_path.write_text(source)
    return h_path, c_path


def build_shared(sources: list[Path], target: Path, cc: str | None = None,
                 extra: tuple[str, ...] = ()) -> Path:
    """Compile ``sources`` into the shared library ``target`` with :data:`CFLAGS`.

    Raises
    ------
    CompilerNotFound
        No compiler.
    OFMPCError
        The compiler failed; its output is in the message.
    """
    compiler = find_compiler(cc)
    cmd = [compiler, *CFLAGS, "-shared", "-fPIC", *extra, "-o", str(target),
           *map(str, sources), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise OFMPCError(f"the generated code did not compile ({' '.join(cmd)}):\n"
                         f"{done.stdout}{done.stderr}")
    return target


def library_path(directory: Path, prefix: str) -> Path:
    """A new file name for a shared library in ``directory``.

    The loader keeps a library loaded under its path: a rebuilt one must get a new name
    to be loaded at all.
    """
    return directory / f"lib{prefix}-{uuid.uuid4().hex[:12]}.so"


def compile(mpc: Any, directory: str | os.PathLike[str] | None = None,  # noqa: A001
            prefix: str = "ofmpc", real: str = "double", *, max_iter: int | None = None,
            cc: str | None = None) -> Any:
    """Export ``mpc`` as C, build it and load it: a stepper with ``step(y, w)``.

    The stepper (:class:`~ofmpc.codegen.CompiledMPC`) starts at rest as ``mpc.reset()``
    does; arguments as :func:`export_c`, ``directory`` defaults to a new temporary one
    (removed when the stepper is) and ``cc`` to ``$CC``, ``gcc`` or ``cc``.

    Raises
    ------
    CompilerNotFound
        No C compiler (the message says what to install).
    ConfigurationError
        As :func:`export_c`.
    """
    from ._stepper import CompiledMPC

    find_compiler(cc)  # fail before writing anything
    out = Path(tempfile.mkdtemp(prefix="ofmpc-c-")) if directory is None else Path(directory)
    data = extract(mpc)
    header, source = render(data, check_prefix(prefix), real, max_iter)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{prefix}.h").write_text(header)
    c_path = out / f"{prefix}.c"
    c_path.write_text(source)
    lib = build_shared([c_path], library_path(out, prefix), cc)
    nza = max([1] + [rd.nz for rd in data.rungs])  # the header's NZA
    sizes = (data.ny, data.nu, data.hs, data.nv, nza, data.o, data.K_pw.shape[1], data.nd,
             data.N)
    stepper = CompiledMPC(ctypes.CDLL(str(lib)), prefix, real, sizes, out,
                          functools.partial(preview_vector, mpc))
    if directory is None:  # a temporary directory goes with the stepper (the library is
        weakref.finalize(stepper, shutil.rmtree, out, True)  # loaded: its file may go)
    return stepper
