"""``MODULE:NAME`` or ``FILE.py:NAME`` -> a controller object, for ``--controller`` and sweeps.

``NAME`` is a class (or any callable) that returns the controller: it is called with the level
when it takes a positional argument, else with none. Problems with the spec itself (no such file
or module, no such name, an object without ``command``) are :class:`ControllerSpecError` (bad
input); an exception raised by the user's code while it is imported or built is a
:class:`~pfarena.controllers.base.ControllerError` (a runtime failure), with one-line messages.
"""

from __future__ import annotations

import difflib
import hashlib
import importlib
import importlib.util
import inspect
import os
import sys

from ..errors import InputError
from .base import ControllerError


class ControllerSpecError(InputError):
    """A ``--controller`` value that names nothing usable (exit 2)."""


def one_line(e: BaseException) -> str:
    """``"ZeroDivisionError: division by zero"``, on one line, at most 300 characters."""
    msg = " ".join(str(e).split())
    return (f"{type(e).__name__}: {msg}" if msg else type(e).__name__)[:300]


def split_spec(spec: str) -> tuple[str, str]:
    where, sep, name = spec.rpartition(":")
    if not sep or not where or not name:
        raise ControllerSpecError(f"--controller {spec}: expected MODULE:CLASS or FILE.py:CLASS, "
                                  "e.g. my_ctrl.py:MyController")
    return where, name


def is_file_spec(where: str) -> bool:
    return where.endswith(".py") or os.sep in where or "/" in where


def absolute_spec(spec: str) -> str:
    """The spec with a file path made absolute (for worker processes with another cwd)."""
    where, name = split_spec(spec)
    return f"{os.path.abspath(where)}:{name}" if is_file_spec(where) else spec


def _import(spec: str, where: str):
    if is_file_spec(where):
        path = os.path.abspath(where)
        if not os.path.isfile(path):
            raise ControllerSpecError(f"--controller {spec}: no such file {where!r}")
        modname = "pfarena_user_" + hashlib.sha1(path.encode()).hexdigest()[:12]
        if modname in sys.modules:
            return sys.modules[modname]
        mspec = importlib.util.spec_from_file_location(modname, path)
        module = importlib.util.module_from_spec(mspec)
        sys.modules[modname] = module
        try:
            mspec.loader.exec_module(module)
        except BaseException as e:
            del sys.modules[modname]
            if isinstance(e, (KeyboardInterrupt, SystemExit)):
                raise
            raise ControllerError(f"--controller {spec}: importing {where} failed: {one_line(e)}") from e
        return module
    try:
        return importlib.import_module(where)
    except ModuleNotFoundError as e:
        if e.name and (where == e.name or where.startswith(e.name + ".")):
            raise ControllerSpecError(f"--controller {spec}: no module named {e.name!r} (give a file path "
                                      "like path/to/my_ctrl.py:MyController, or a module on sys.path)") from None
        raise ControllerError(f"--controller {spec}: importing {where} failed: {one_line(e)}") from e
    except Exception as e:
        raise ControllerError(f"--controller {spec}: importing {where} failed: {one_line(e)}") from e


def _takes_argument(factory) -> bool:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return False
    for p in sig.parameters.values():
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD, p.VAR_POSITIONAL):
            return True
    return False


def load_factory(spec: str):
    """The class (or callable) that ``spec`` names, imported; ControllerSpecError when there is none."""
    where, name = split_spec(spec)
    module = _import(spec, where)
    if not hasattr(module, name):
        names = [k for k, v in vars(module).items() if not k.startswith("_") and inspect.isclass(v)]
        close = difflib.get_close_matches(name, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else (f" (it has: {', '.join(names[:8])})" if names else "")
        raise ControllerSpecError(f"--controller {spec}: {where} has no {name!r}{hint}")
    factory = getattr(module, name)
    if not callable(factory):
        raise ControllerSpecError(f"--controller {spec}: {name!r} is not a class or a function")
    return factory


def make_controller(spec: str, level):
    """Import ``spec`` and build the controller for ``level`` (module docstring)."""
    factory = load_factory(spec)
    try:
        obj = factory(level) if _takes_argument(factory) else factory()
    except Exception as e:
        raise ControllerError(f"--controller {spec}: building the controller failed: {one_line(e)}") from e
    if not callable(getattr(obj, "command", None)):
        raise ControllerSpecError(f"--controller {spec}: the object it makes has no command(state) method")
    return obj
