"""Loading result pickles of other methods without running their code.

NOCS-style result files (``pred_RTs``, ``pred_scales`` ...) and GenPose++'s
``detect_match.pkl`` are Python pickles. ``pickle.load`` executes whatever callable a
pickle names (``os.system``, ``builtins.eval`` ...), so a result file from elsewhere is
code, not data. :func:`load_restricted` unpickles with a :class:`pickle.Unpickler` whose
``find_class`` admits only

* numpy array reconstruction: ``numpy(._)core.multiarray._reconstruct``,
  ``numpy(._)core.multiarray.scalar``, ``numpy(._)core.numeric._frombuffer``,
  ``numpy.ndarray``, ``numpy.dtype``;
* builtins containers and scalars (``dict``, ``list``, ``tuple``, ``set``, ``frozenset``,
  ``str``, ``bytes``, ``bytearray``, ``int``, ``float``, ``complex``, ``bool``);
* ``_codecs.encode`` restricted to latin-1 (protocol-2 pickles store ``bytes`` that way);
* classes a caller maps to inert stand-ins (``stand_ins``): plain attribute holders
  that run no code of the original class (their state is only stored in ``__dict__``).

Anything else raises :class:`~pipeline.core.errors.InputError` naming the file and the
forbidden ``module.name``, before the callable is ever called.
"""
from __future__ import annotations

import _compat_pickle
import importlib
import pickle
from pathlib import Path

from ..core.errors import InputError

_BUILTINS = frozenset({"dict", "list", "tuple", "set", "frozenset", "str", "bytes", "bytearray", "int", "float",
                       "complex", "bool"})
#: (module, name) → (submodule of numpy's core, attribute): the array reconstruction entry points.
_NUMPY = {
    (f"{core}.{sub}", name): (sub, name)
    for core in ("numpy.core", "numpy._core")
    for sub, name in (("multiarray", "_reconstruct"), ("multiarray", "scalar"), ("numeric", "_frombuffer"))
}


class StandIn:
    """Inert replacement for a class named in a pickle: keeps the pickled state as
    attributes, runs nothing of the original. ``pickled_class`` names the original."""

    pickled_class = "?"

    def __setstate__(self, state):
        # dataclasses pickle their __dict__ (or (dict, slots) pairs); both become attributes.
        if isinstance(state, tuple) and len(state) == 2:
            state = {**(state[0] or {}), **(state[1] or {})}
        if not isinstance(state, dict):
            raise pickle.UnpicklingError(f"unexpected state for {self.pickled_class}")
        self.__dict__.update(state)


def stand_in(qualified_name: str) -> type:
    """A fresh :class:`StandIn` subclass for ``"module.Class"``."""
    return type(qualified_name.rsplit(".", 1)[-1], (StandIn,), {"pickled_class": qualified_name})


def _latin1_encode(text, encoding="latin1"):
    if encoding.replace("-", "").lower() != "latin1" or not isinstance(text, str):
        raise pickle.UnpicklingError("_codecs.encode is admitted for latin-1 strings only")
    return text.encode("latin1")


def _numpy_attr(sub: str, name: str):
    for core in ("numpy._core", "numpy.core"):
        try:
            return getattr(importlib.import_module(f"{core}.{sub}"), name)
        except (ImportError, AttributeError):
            continue
    raise pickle.UnpicklingError(f"numpy has no {sub}.{name}")


class RestrictedUnpickler(pickle.Unpickler):
    """``find_class`` admits the allow-list above and the given stand-ins only."""

    def __init__(self, file, stand_ins: dict[str, type] | None = None):
        super().__init__(file, encoding="latin1")  # Python 2 str in numpy state is bytes (numpy's advice)
        self.stand_ins = dict(stand_ins or {})
        self.refused: str | None = None

    def find_class(self, module: str, name: str):
        # Python 2 names (protocol 0-2 pickles say __builtin__), mapped as pickle's fix_imports does
        module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        qualified = f"{module}.{name}"
        if qualified in self.stand_ins:
            return self.stand_ins[qualified]
        if module == "builtins" and name in _BUILTINS:
            return getattr(__import__("builtins"), name)
        if (module, name) in _NUMPY:
            return _numpy_attr(*_NUMPY[(module, name)])
        if module == "numpy" and name in ("ndarray", "dtype"):
            return getattr(importlib.import_module("numpy"), name)
        if module == "_codecs" and name == "encode":
            return _latin1_encode
        self.refused = qualified
        raise pickle.UnpicklingError(f"forbidden class {qualified}")


def load_restricted(path: str | Path, stand_ins: dict[str, type] | None = None):
    """The object of the pickle file ``path``, unpickled with :class:`RestrictedUnpickler`.

    ``stand_ins``: ``{"module.Class": StandIn subclass}`` for result classes the caller
    knows (see :func:`stand_in`). Errors (missing file, a forbidden class, a corrupt
    pickle) are :class:`InputError` naming the file.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            unpickler = RestrictedUnpickler(f, stand_ins)
            try:
                return unpickler.load()
            except pickle.UnpicklingError as e:
                if unpickler.refused:
                    raise InputError(f"refused to unpickle {unpickler.refused}: only numpy arrays, builtins "
                                     "containers and known result classes are loaded (a pickle can run code)",
                                     path) from None
                raise InputError(f"not a readable pickle: {e}", path) from None
            except (EOFError, ValueError, TypeError, AttributeError, IndexError, KeyError, ImportError) as e:
                raise InputError(f"not a readable pickle: {type(e).__name__}: {e}", path) from None
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except IsADirectoryError:
        raise InputError("is a folder, expected a pickle file", path) from None
