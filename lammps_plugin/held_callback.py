"""The compiled ``fix external`` callback: held forces without entering Python.

With the adaptive rule (``bem_adapt`` > 0, :mod:`.update_rule`) most callbacks only
gather the positions, find the closest pair, fit each fragment's rotation, measure the
motion m and write the last forces turned with their fragments -- a few microseconds of
compiled work (:func:`lammps_plugin.coupling.gather_and_hold`).  Through ctypes and the
Python callback the same callback cost ~40 us, 1.7 M times in a full impact.  Here LAMMPS
calls a numba ``cfunc`` directly (``lammps_set_fix_external_callback`` takes any C
function).  It reads the coupling's arrays from a table of addresses (``slots``, int64,
passed as the callback's ``void *`` argument) and, when it holds the forces, returns.
Anything else -- m >= bem_adapt, the first call, patch shells intersecting, LAMMPS having
reordered its atoms, an error recorded earlier -- goes to the Python callback
(:meth:`lammps_plugin.coupling.Coupling.raw_callback`) through a ctypes function pointer
whose address is in the table; afterwards Python refreshes the table (:func:`publish`),
since a solve replaces the arrays.  The decision is the Python path's own (same kernel),
so a run holds and solves at exactly the same steps either way.

Layout of ``slots`` (int64): the data addresses of ids, order, pos, radii and of the last
solve's :class:`lammps_plugin.update_rule.HoldState` (pos_last, forces_last, pi, pj, inv_d2,
gfar, labels, R, params; members and first, its fragments grouped, at the end); N, the number of near pairs, the number of fragments, holding
(0/1), the number of callbacks held here since the last :func:`take_held`, the fallback's
address, the time-stamp ticks spent, the address of the hold's per-sphere held motions
(``debt``, local re-solves), members, first, and the number of held callbacks that measured
far pairs one by one.
"""
from __future__ import annotations

import ctypes
import platform
import time

import numpy as np
from llvmlite import ir
from numba import carray, cfunc, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from .coupling import gather_and_hold   # (coupling imports this module only when it registers)
from .update_rule import NPARAMS

(IDS, ORDER, POS, RADII, POS_LAST, F_LAST, PI, PJ, INV_D2, GFAR, LABELS, ROT, PARAMS,
 N, NPAIRS, NCOMP, HOLDING, HELD, FALLBACK, TICKS, DEBT, MEMBERS, FIRST, HELD_FAR) = range(24)
NSLOTS = 24

#: the time-stamp counter read by the callback (x86: rdtsc, constant rate on current CPUs);
#: elsewhere LLVM's cycle counter may trap in user space, so the callback is not timed there
TIMED = platform.machine().lower() in ("x86_64", "amd64")

#: the fallback's C signature: fix external's FnPtr (void *, bigint, int, tagint *, double **, double **)
FALLBACK_TYPE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int64, ctypes.c_int, ctypes.c_void_p,
                                 ctypes.c_void_p, ctypes.c_void_p)


def _pointer_from_address(dtype):
    """An intrinsic: int64 address -> dtype * (for numba.carray)."""
    @intrinsic
    def cast(typingctx, addr):
        sig = types.CPointer(dtype)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(dtype)))
        return sig, codegen
    return cast


_f64 = _pointer_from_address(types.float64)
_i64 = _pointer_from_address(types.int64)


@intrinsic
def _call(typingctx, addr, caller, step, nlocal, tag, x, f):
    """Call the C function at ``addr`` with fix external's callback arguments."""
    sig = types.void(addr, caller, step, nlocal, tag, x, f)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [context.get_value_type(t) for t in signature.args[1:]])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, args[1:])
        return context.get_dummy_value()
    return sig, codegen


@intrinsic
def _ticks(typingctx):
    """The time-stamp counter (llvm.readcyclecounter)."""
    sig = types.int64()

    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])
    return sig, codegen


@njit(cache=True)
def _ticks_now():
    return _ticks() if TIMED else 0


def _held(caller, ntimestep, nlocal, tag_p, x_pp, f_pp):
    s = carray(caller, NSLOTS, np.int64)
    t0 = _ticks() if TIMED else 0
    n = s[N]
    if s[HOLDING] == 1 and nlocal == n:
        npairs = s[NPAIRS]
        ncomp = s[NCOMP]
        i, j, d, gap, m, far = gather_and_hold(
            carray(x_pp[0], (n, 3)), carray(tag_p, n), carray(_i64(s[ORDER]), n), carray(_i64(s[IDS]), n),
            carray(_f64(s[POS]), (n, 3)), carray(_f64(s[POS_LAST]), (n, 3)), carray(_f64(s[F_LAST]), (n, 3)),
            carray(_i64(s[PI]), npairs), carray(_i64(s[PJ]), npairs), carray(_f64(s[INV_D2]), npairs),
            carray(_f64(s[GFAR]), (ncomp, ncomp)), carray(_i64(s[LABELS]), n),
            carray(_i64(s[MEMBERS]), n), carray(_i64(s[FIRST]), ncomp + 1), carray(_f64(s[ROT]), (ncomp, 3, 3)), carray(_f64(s[PARAMS]), NPARAMS), carray(_f64(s[RADII]), n),
            carray(f_pp[0], (n, 3)), carray(_f64(s[DEBT]), n))
        if i != -2 and gap >= 0.0 and m < carray(_f64(s[PARAMS]), NPARAMS)[0]:
            s[HELD] += 1
            s[HELD_FAR] += far
            if TIMED:
                s[TICKS] += _ticks() - t0
            return
    _call(s[FALLBACK], caller, ntimestep, nlocal, tag_p, x_pp, f_pp)


def _make(tagint):
    sig = types.void(types.voidptr, types.int64, types.intc, types.CPointer(tagint),
                     types.CPointer(types.CPointer(types.float64)), types.CPointer(types.CPointer(types.float64)))
    return cfunc(sig, cache=True)(_held)


_CFUNCS = {}


def compiled_callback(tagint_ctype):
    """The cfunc for LAMMPS's tagint (ctypes.c_int64 or c_int32): its ``.address``."""
    key = ctypes.sizeof(tagint_ctype)
    if key not in _CFUNCS:
        _CFUNCS[key] = _make(types.int64 if key == 8 else types.int32)
    return _CFUNCS[key]


def _addr(a, dtype, shape=None):
    """Address of ``a``'s data, after checking what the cfunc will assume of it."""
    if not (isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous
            and (shape is None or a.shape == shape)):
        raise TypeError(f"held_callback: array of dtype {dtype} and shape {shape} expected, got "
                        f"{getattr(a, 'dtype', type(a))} {getattr(a, 'shape', '')}")
    return a.ctypes.data


def publish(slots, *, ids, order, pos, radii, fallback_address, hold=None):
    """Fill ``slots`` for the next callbacks.  ``hold``: None (every callback goes to the
    fallback) or the last solve's :class:`lammps_plugin.update_rule.HoldState`, kept alive
    by the caller."""
    n = len(ids)
    slots[IDS] = _addr(ids, np.int64, (n,))
    slots[ORDER] = _addr(order, np.int64, (n,))
    slots[POS] = _addr(pos, np.float64, (n, 3))
    slots[RADII] = _addr(radii, np.float64, (n,))
    slots[N] = n
    slots[FALLBACK] = int(fallback_address)
    slots[HOLDING] = 0
    if hold is not None:
        npairs, ncomp = len(hold.pi), hold.R.shape[0]
        slots[POS_LAST] = _addr(hold.pos_last, np.float64, (n, 3))
        slots[F_LAST] = _addr(hold.forces_last, np.float64, (n, 3))
        slots[PI] = _addr(hold.pi, np.int64, (npairs,))
        slots[PJ] = _addr(hold.pj, np.int64, (npairs,))
        slots[INV_D2] = _addr(hold.inv_d2, np.float64, (npairs,))
        slots[GFAR] = _addr(hold.gfar, np.float64, (ncomp, ncomp))
        slots[LABELS] = _addr(hold.labels, np.int64, (n,))
        slots[MEMBERS] = _addr(hold.members, np.int64, (n,))
        slots[FIRST] = _addr(hold.first, np.int64, (ncomp + 1,))
        slots[ROT] = _addr(hold.R, np.float64, (ncomp, 3, 3))
        slots[PARAMS] = _addr(hold.params, np.float64, (NPARAMS,))
        slots[DEBT] = _addr(hold.debt, np.float64, (n,))
        slots[NPAIRS] = npairs
        slots[NCOMP] = ncomp
        slots[HOLDING] = 1


class TickClock:
    """Seconds per time-stamp tick, from the counter against time.perf_counter between the
    first and the latest :meth:`rate` calls (0 where the callback is not timed)."""

    def __init__(self):
        self.t0, self.k0 = time.perf_counter(), int(_ticks_now())

    def rate(self) -> float:
        dt, dk = time.perf_counter() - self.t0, int(_ticks_now()) - self.k0
        return dt / dk if TIMED and dk > 0 and dt > 0.01 else 0.0


def take_held(slots, clock: TickClock | None = None) -> tuple[int, int, float]:
    """(callbacks held in compiled code, how many of them measured far pairs one by one, their time [s])
    since the last call; resets them.  The time needs ``clock`` (0.0 without one, where
    untimed, or before 10 ms have passed)."""
    k, k_far, ticks = int(slots[HELD]), int(slots[HELD_FAR]), int(slots[TICKS])
    slots[HELD] = 0
    slots[HELD_FAR] = 0
    rate = clock.rate() if clock is not None else 0.0
    if ticks and not rate:
        return k, k_far, 0.0          # the ticks wait for a later call, when the rate is known
    slots[TICKS] = 0
    return k, k_far, ticks * rate
