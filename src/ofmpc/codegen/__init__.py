"""Generated C99 for the whole control step, equal to the Python controller's.

:func:`export_c` writes a self-contained ``PREFIX.h``/``PREFIX.c`` pair (static constant
data, no heap, no recursion, bounded loops, only ``<math.h>`` and ``<string.h>``);
:func:`compile` builds and loads it with the system C compiler as a
:class:`CompiledMPC` whose ``step(y, w)`` runs in lockstep with :meth:`ofmpc.MPC.step`.
See the README section "Code generation (C99)".
"""

from ._build import CFLAGS, CompilerNotFound, compile, export_c, find_compiler
from ._extract import StepData, extract, refuse_reason
from ._lockstep import Lockstep, lockstep
from ._stepper import CompiledMPC
from ._twin import LockstepMPC

__all__ = ["CFLAGS", "CompiledMPC", "CompilerNotFound", "Lockstep", "LockstepMPC", "StepData",
           "compile", "export_c", "extract", "find_compiler", "lockstep", "refuse_reason"]
