"""Loading SACHA model zips without running code from the file (``SACHA.load(..., trusted=False)``, the default).

An SB3 model zip holds ``data`` (JSON) and the state dicts (``policy.pth`` ...). SB3 writes the fields JSON cannot
hold (classes, spaces, schedules, deques...) as base64 cloudpickle, and ``SB3's load`` unpickles them: a crafted zip
runs any code it likes there. PyTorch's answer for its files is ``torch.load(weights_only=True)``, which SB3 already
uses for the ``.pth`` entries; this module is the same answer for ``data``. Every pickled field is *described*, never
unpickled:

* the pickle bytes are read opcode by opcode (:func:`describe_pickle`) into inert nodes (:class:`Global` for a
  reference to a named class, :class:`Call` for a call or an object construction) -- nothing is imported, called
  or built while reading;
* each field is then rebuilt from its description by an explicit recipe: a class reference only to a class of an
  allowed module that has the type the field needs (a ``SACHAPolicy`` subclass for ``policy_class``...), an object
  only of a short list of plain-data classes (SB3's schedules and ``TrainFreq``, the curriculum, deques, numpy
  scalars and arrays); the spaces come from the JSON text SB3 writes beside the pickle (``Box(-1.0, 1.0, (3, 3, 9,
  9), float32)``), checked by rebuilding that text;
* the episode state of the last rollout (``_last_obs``...) is not rebuilt: a loaded model resets its environment
  before training in any case.

A field the recipes do not cover is refused with :class:`UnsafeModelError` naming it; ``trusted=True`` (a file you
made or trust) loads it with SB3's own unpickling, and ``custom_objects`` supplies a field's value as in SB3.
"""

from __future__ import annotations

import base64
import binascii
import collections
import enum
import importlib
import io
import json
import os
import pathlib
import pickletools
import re
import typing
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

__all__ = [
    "Call",
    "Global",
    "ModelFileError",
    "ModelNotFoundError",
    "UnsafeModelError",
    "check_model_file",
    "describe_pickle",
    "open_model",
    "read_data",
    "safe_custom_objects",
]


class ModelFileError(ValueError):
    """A file that is not a loadable SACHA model zip; the message is one line naming the file."""


class ModelNotFoundError(FileNotFoundError, ModelFileError):
    """No model file at the path given (nor with ``.zip`` added)."""


class UnsafeModelError(ModelFileError):
    """The zip's ``data`` holds a pickled field the safe loader cannot rebuild without running it."""


# ------------------------------------------------------------------ reading a pickle without running it
@dataclass(eq=False)
class Global:
    """A reference to ``module.name`` (pickle's GLOBAL / STACK_GLOBAL), not imported."""

    module: str
    name: str

    def __str__(self) -> str:
        return f"{self.module}.{self.name}"


@dataclass(eq=False)
class Call:
    """``func(*args)`` (REDUCE) or ``cls.__new__(cls, *args)`` (NEWOBJ), not performed; BUILD's ``state`` and the
    items APPENDS / SETITEMS add to the result are recorded beside it."""

    func: Any
    args: tuple[Any, ...]
    new: bool = False
    state: Any = None
    items: list[Any] = field(default_factory=list)
    entries: list[tuple[Any, Any]] = field(default_factory=list)


class _Mark:
    pass


_MARK = _Mark()
_PUSH_ARG = frozenset({
    "INT", "BININT", "BININT1", "BININT2", "LONG", "LONG1", "LONG4", "FLOAT", "BINFLOAT", "STRING", "BINSTRING",
    "SHORT_BINSTRING", "UNICODE", "BINUNICODE", "SHORT_BINUNICODE", "BINUNICODE8", "BINBYTES", "SHORT_BINBYTES",
    "BINBYTES8",
})


def _pop_mark(stack: list[Any]) -> list[Any]:
    for k in range(len(stack) - 1, -1, -1):
        if stack[k] is _MARK:
            items = stack[k + 1:]
            del stack[k:]
            return items
    raise ValueError("MARK missing")


def _append(target: Any, items: list[Any]) -> None:
    if isinstance(target, list):
        target.extend(items)
    elif isinstance(target, Call):
        target.items.extend(items)
    else:
        raise ValueError(f"APPENDS on {type(target).__name__}")


def _set_items(target: Any, items: list[Any]) -> None:
    if len(items) % 2:
        raise ValueError("odd SETITEMS")
    pairs = list(zip(items[::2], items[1::2]))
    if isinstance(target, dict):
        for key, value in pairs:
            target[key] = value
    elif isinstance(target, Call):
        target.entries.extend(pairs)
    else:
        raise ValueError(f"SETITEMS on {type(target).__name__}")


def describe_pickle(payload: bytes) -> Any:  # noqa: C901 - one branch per opcode
    """The value a pickle would build, as plain containers and inert :class:`Global` / :class:`Call` nodes.

    Only the opcodes of plain data, class references, calls and object construction are understood (ValueError on
    any other, e.g. persistent ids or extension codes); nothing is imported or called.
    """
    stack: list[Any] = []
    memo: dict[int, Any] = {}
    arg: Any  # the opcode's argument: its type depends on the opcode (None for those without one)
    for opcode, arg, _ in pickletools.genops(payload):
        name = opcode.name
        if name in ("PROTO", "FRAME"):
            continue
        if name == "STOP":
            if len(stack) != 1:
                raise ValueError("malformed pickle")
            return stack[0]
        if name in _PUSH_ARG:
            stack.append(arg)
        elif name == "BYTEARRAY8":
            stack.append(bytes(arg))
        elif name == "NONE":
            stack.append(None)
        elif name in ("NEWTRUE", "NEWFALSE"):
            stack.append(name == "NEWTRUE")
        elif name == "MARK":
            stack.append(_MARK)
        elif name == "MEMOIZE":
            memo[len(memo)] = stack[-1]
        elif name in ("PUT", "BINPUT", "LONG_BINPUT"):
            memo[int(arg)] = stack[-1]
        elif name in ("GET", "BINGET", "LONG_BINGET"):
            stack.append(memo[int(arg)])
        elif name == "POP":
            stack.pop()
        elif name == "POP_MARK":
            _pop_mark(stack)
        elif name == "DUP":
            stack.append(stack[-1])
        elif name == "EMPTY_TUPLE":
            stack.append(())
        elif name in ("TUPLE1", "TUPLE2", "TUPLE3"):
            size = int(name[-1])
            items: tuple[Any, ...] | list[Any] = tuple(stack[-size:])
            del stack[-size:]
            stack.append(items)
        elif name == "TUPLE":
            stack.append(tuple(_pop_mark(stack)))
        elif name == "EMPTY_LIST":
            stack.append([])
        elif name == "LIST":
            stack.append(_pop_mark(stack))
        elif name == "APPEND":
            value = stack.pop()
            _append(stack[-1], [value])
        elif name == "APPENDS":
            items = _pop_mark(stack)
            _append(stack[-1], items)
        elif name == "EMPTY_DICT":
            stack.append({})
        elif name == "DICT":
            items = _pop_mark(stack)
            stack.append(dict(zip(items[::2], items[1::2])))
        elif name == "SETITEM":
            value, key = stack.pop(), stack.pop()
            _set_items(stack[-1], [key, value])
        elif name == "SETITEMS":
            items = _pop_mark(stack)
            _set_items(stack[-1], items)
        elif name == "EMPTY_SET":
            stack.append(set())
        elif name == "ADDITEMS":
            items = _pop_mark(stack)
            stack[-1].update(items)
        elif name == "FROZENSET":
            stack.append(frozenset(_pop_mark(stack)))
        elif name == "GLOBAL":
            module, _, qualname = str(arg).partition(" ")
            stack.append(Global(module, qualname))
        elif name == "STACK_GLOBAL":
            qualname, module = stack.pop(), stack.pop()
            if not isinstance(module, str) or not isinstance(qualname, str):
                raise ValueError("STACK_GLOBAL of non-strings")
            stack.append(Global(module, qualname))
        elif name == "REDUCE":
            args, func = stack.pop(), stack.pop()
            stack.append(Call(func, tuple(args)))
        elif name == "NEWOBJ":
            args, cls = stack.pop(), stack.pop()
            stack.append(Call(cls, tuple(args), new=True))
        elif name == "NEWOBJ_EX":
            kwargs, args, cls = stack.pop(), stack.pop(), stack.pop()
            if kwargs:
                raise ValueError("NEWOBJ_EX with keyword arguments")
            stack.append(Call(cls, tuple(args), new=True))
        elif name == "BUILD":
            state = stack.pop()
            target = stack[-1]
            if not isinstance(target, Call):
                raise ValueError(f"BUILD on {type(target).__name__}")
            target.state = state
        else:
            raise ValueError(f"unsupported pickle opcode {name}")
    raise ValueError("pickle without STOP")


# ------------------------------------------------------------------ rebuilding from a description
#: modules whose classes a description may name (imported only when named, and only these)
_CLASS_MODULES = ("sb3_sacha.", "stable_baselines3.", "torch.nn.modules.", "torch.optim.", "collections", "numpy")
#: plain-data classes an object description may construct: qualified name -> how
_PLAIN_CLASSES = {
    "stable_baselines3.common.type_aliases.TrainFreq": "tuple",
    "stable_baselines3.common.utils.LinearSchedule": "dict",
    "stable_baselines3.common.utils.ConstantSchedule": "dict",
    "stable_baselines3.common.utils.FloatSchedule": "dict",
    "sb3_sacha.common.curriculum.Curriculum": "setstate",
    "sb3_sacha.common.curriculum.Task": "dict",
}
_NUMPY_DTYPE = re.compile(r"[<>|=]?(?:b1|[iuf][1248]|f16|c8|c16|\?)")


class _Refused(Exception):
    """A description the recipes do not cover (the message says what it is)."""


def _resolve_class(ref: Global) -> type:
    """The class ``ref`` names, if its module is one of ``_CLASS_MODULES`` and it is a class."""
    if not any(ref.module == prefix.rstrip(".") or ref.module.startswith(prefix) for prefix in _CLASS_MODULES):
        raise _Refused(f"a reference to {ref}")
    try:
        target: Any = importlib.import_module(ref.module)
        for part in ref.name.split("."):
            target = getattr(target, part)
    except (ImportError, AttributeError):
        raise _Refused(f"a reference to {ref}, which does not exist here") from None
    if not isinstance(target, type):
        raise _Refused(f"a reference to {ref}, which is not a class")
    return target


def _numpy_dtype(node: Any) -> np.dtype:
    if not (isinstance(node, Call) and isinstance(node.func, Global) and node.func.module == "numpy"
            and node.func.name == "dtype" and node.args and isinstance(node.args[0], str)
            and _NUMPY_DTYPE.fullmatch(node.args[0])):
        raise _Refused("a numpy dtype description it does not know")
    dtype = np.dtype(node.args[0])
    state = node.state
    if isinstance(state, tuple) and len(state) > 1 and state[1] in ("<", ">"):
        dtype = dtype.newbyteorder(state[1])
    return dtype


_NOT_BUILTIN = object()


def _rebuild_builtin(node: Call, qualified: str) -> Any:
    """numpy scalars and arrays, deques; ``_NOT_BUILTIN`` for other calls."""
    if qualified in ("numpy._core.multiarray.scalar", "numpy.core.multiarray.scalar") and len(node.args) == 2:
        dtype, data = _numpy_dtype(node.args[0]), node.args[1]
        if not isinstance(data, bytes) or len(data) != dtype.itemsize:
            raise _Refused("a malformed numpy scalar")
        return np.frombuffer(data, dtype=dtype)[0].copy()
    if qualified in ("numpy._core.numeric._frombuffer", "numpy.core.numeric._frombuffer") and len(node.args) == 4:
        data, dtype, shape, order = node.args
        dtype = _numpy_dtype(dtype)
        if not isinstance(data, bytes) or not isinstance(shape, tuple) or order not in ("C", "F"):
            raise _Refused("a malformed numpy array")
        return np.frombuffer(data, dtype=dtype).reshape(shape, order=order).copy()
    if qualified == "collections.deque":
        if len(node.args) not in (0, 1, 2) or (node.args and not isinstance(node.args[0], (tuple, list))):
            raise _Refused("a malformed deque")
        maxlen = node.args[1] if len(node.args) == 2 else None
        if maxlen is not None and not isinstance(maxlen, int):
            raise _Refused("a malformed deque")
        return collections.deque([rebuild(item) for item in [*(node.args[0] if node.args else ()), *node.items]],
                                 maxlen=maxlen)
    return _NOT_BUILTIN


def _rebuild_call(node: Call) -> Any:
    func = node.func
    if not isinstance(func, Global):
        raise _Refused("a call of something that is not a named class")
    qualified = str(func)
    value = _rebuild_builtin(node, qualified)
    if value is not _NOT_BUILTIN:
        return value
    try:
        cls = _resolve_class(func)
    except _Refused:
        raise _Refused(f"a call of {qualified}") from None
    if issubclass(cls, enum.Enum) and not node.new and len(node.args) == 1 and isinstance(node.args[0], (str, int)):
        try:
            return cls(node.args[0])
        except ValueError:
            raise _Refused(f"an unknown {qualified} value") from None
    how = _PLAIN_CLASSES.get(f"{cls.__module__}.{cls.__qualname__}") if node.new else None
    if how is None:
        raise _Refused(f"a call of {qualified}")
    if node.items or node.entries:
        raise _Refused(f"a malformed {qualified}")
    args = tuple(rebuild(arg) for arg in node.args)
    if how == "tuple":
        if node.state is not None:
            raise _Refused(f"a malformed {qualified}")
        return cls.__new__(cls, *args)
    if args:
        raise _Refused(f"a malformed {qualified}")
    state = rebuild(node.state) if node.state is not None else {}
    if not isinstance(state, dict) or not all(isinstance(key, str) for key in state):
        raise _Refused(f"a malformed {qualified}")
    obj = typing.cast(Any, cls).__new__(cls)  # the class's own __new__ (mypy would take type.__new__)
    if how == "setstate":
        obj.__setstate__(state)
    else:
        obj.__dict__.update(state)
    return obj


def rebuild(node: Any) -> Any:
    """The value a description stands for, by the recipes above; ``_Refused`` for anything else."""
    if node is None or isinstance(node, (bool, int, float, str, bytes)):
        return node
    if isinstance(node, list):
        return [rebuild(item) for item in node]
    if isinstance(node, tuple):
        return tuple(rebuild(item) for item in node)
    if isinstance(node, (set, frozenset)):
        return type(node)(rebuild(item) for item in node)
    if isinstance(node, dict):
        return {rebuild(key): rebuild(value) for key, value in node.items()}
    if isinstance(node, Global):
        return _resolve_class(node)
    if isinstance(node, Call):
        return _rebuild_call(node)
    raise _Refused(f"a {type(node).__name__}")


# ------------------------------------------------------------------ the spaces, from SB3's JSON description
_NUMBER = r"-?(?:inf|nan|\d+(?:\.\d*)?(?:e[-+]?\d+)?)"
_BOX = re.compile(rf"'(?P<key>[A-Za-z_]\w*)': Box\((?P<low>{_NUMBER}), (?P<high>{_NUMBER}), \((?P<shape>[\d, ]*)\), "
                  rf"(?P<dtype>float32|float64|int64|int32|int16|int8|uint8|bool)\)")


def _observation_space(entry: dict[str, Any]) -> spaces.Dict:
    """The Dict of Boxes that SB3's JSON text of the space describes (checked by rebuilding that text), with the
    former key names of older files renamed (:func:`~sb3_sacha.common.type_aliases.rename_legacy_observation_keys`)."""
    from sb3_sacha.common.type_aliases import rename_legacy_observation_keys

    text = entry.get("spaces")
    if entry.get(":type:") != "<class 'gymnasium.spaces.dict.Dict'>" or not isinstance(text, str):
        raise _Refused(f"an observation space of type {entry.get(':type:')}")
    boxes: dict[str, spaces.Space] = {}
    for match in _BOX.finditer(text):
        shape = tuple(int(part) for part in match["shape"].split(",") if part.strip())
        dtype = np.dtype(match["dtype"])
        cast = float if dtype.kind == "f" else int
        boxes[match["key"]] = spaces.Box(cast(match["low"]), cast(match["high"]), shape=shape, dtype=dtype)
    space = spaces.Dict(boxes)
    if str(space.spaces) != text:
        raise _Refused("an observation space other than a Dict of uniform Boxes")
    return rename_legacy_observation_keys(space)


def _action_space(entry: dict[str, Any]) -> spaces.Discrete:
    if entry.get(":type:") != "<class 'gymnasium.spaces.discrete.Discrete'>":
        raise _Refused(f"an action space of type {entry.get(':type:')}")
    try:
        return spaces.Discrete(int(entry["n"]), start=int(entry.get("start", 0)))
    except (KeyError, TypeError, ValueError):
        raise _Refused("a malformed Discrete action space") from None


# ------------------------------------------------------------------ the model file
#: episode state of the last rollout: not rebuilt (the environment is reset before training in any case)
_DROPPED = frozenset({"_last_obs", "_last_original_obs", "_last_episode_starts", "lr_schedule"})
#: statistics windows: rebuilt when they hold plain data, else started afresh
_OPTIONAL = frozenset({"ep_info_buffer", "ep_success_buffer"})


def _label(path: Any) -> str:
    return os.fspath(path) if isinstance(path, (str, os.PathLike)) else "<file object>"


def open_model(path: str | os.PathLike | io.BufferedIOBase) -> tuple[pathlib.Path | io.BytesIO, str]:
    """(what to read, its name for messages): the file at ``path`` (or ``path + ".zip"``, as SB3 looks for it), or
    the bytes of a file object; :class:`ModelFileError` for a missing file, a folder or a file that is no zip."""
    if not isinstance(path, (str, os.PathLike)):
        try:
            data = path.read()
        except (AttributeError, OSError) as error:
            raise ModelFileError(f"cannot read the model from {type(path).__name__} ({error})") from None
        if not isinstance(data, bytes) or not zipfile.is_zipfile(io.BytesIO(data)):
            raise ModelFileError("<file object>: not a model zip (not a zip file)")
        return io.BytesIO(data), "<file object>"
    file = pathlib.Path(path)
    if not file.exists() and file.suffix != ".zip" and file.with_name(file.name + ".zip").exists():
        file = file.with_name(file.name + ".zip")
    if not file.exists():
        also = f" (nor {file}.zip)" if file.suffix != ".zip" else ""
        raise ModelNotFoundError(f"no model file {file}{also}")
    if file.is_dir():
        raise ModelFileError(f"{file}: is a folder, expected a model zip")
    if not zipfile.is_zipfile(file):
        raise ModelFileError(f"{file}: not a model zip (not a zip file)")
    return file, str(file)


def read_data(source: pathlib.Path | io.BytesIO, label: str) -> dict[str, Any]:
    """The ``data`` entry of a model zip as parsed JSON, never unpickled; ModelFileError unless an SB3 model zip."""
    if isinstance(source, io.BytesIO):
        source.seek(0)
    try:
        with zipfile.ZipFile(source) as archive:
            names = set(archive.namelist())
            if "data" not in names:
                raise ModelFileError(f"{label}: not an SB3 model zip (no 'data' entry)")
            if "policy.pth" not in names:
                raise ModelFileError(f"{label}: not an SB3 model zip (no 'policy.pth' entry)")
            text = archive.read("data").decode("utf-8")
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError) as error:
        raise ModelFileError(f"{label}: cannot read the model zip ({error})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise ModelFileError(f"{label}: not an SB3 model zip ('data' is not JSON: {error})") from None
    if not isinstance(data, dict):
        raise ModelFileError(f"{label}: not an SB3 model zip ('data' is not a JSON object)")
    return data


def _policy_reference(data: dict[str, Any], label: str) -> Global | None:
    entry = data.get("policy_class")
    if not isinstance(entry, dict) or ":serialized:" not in entry:
        return None
    try:
        node = describe_pickle(base64.b64decode(entry[":serialized:"].encode()))
    except (ValueError, binascii.Error, AttributeError):
        return None
    return node if isinstance(node, Global) else None


def _check_sacha_policy(value: Any, data: dict[str, Any], label: str) -> None:
    from sb3_sacha.sacha.policies import SACHAPolicy

    if isinstance(value, type) and issubclass(value, SACHAPolicy):
        return
    name = value.__name__ if isinstance(value, type) else type(value).__name__
    raise ModelFileError(f"{label}: holds a {name} model ({getattr(value, '__module__', '?')}), not a SACHA one")


def safe_custom_objects(data: dict[str, Any], label: str, custom_objects: dict[str, Any] | None = None) -> dict[str, Any]:
    """``custom_objects`` for SB3's load that give every pickled field of ``data`` its value rebuilt from a safe
    description (or None for the rollout state), so that SB3 unpickles nothing; UnsafeModelError for a field the
    recipes do not cover, ModelFileError for a file that is not a SACHA model."""
    from sb3_sacha.common.buffers import MultiAgentReplayBuffer

    objects = dict(custom_objects or {})
    reference = _policy_reference(data, label)
    if "policy_class" not in objects:
        if reference is None:
            raise ModelFileError(f"{label}: not a SACHA model zip (no readable 'policy_class')")
        if not reference.module.startswith("sb3_sacha."):
            sacha = " (a custom policy: pass custom_objects={'policy_class': ...} or trusted=True)" \
                if not reference.module.startswith("stable_baselines3") else ""
            raise ModelFileError(f"{label}: holds a {reference.name} model ({reference.module}), not a SACHA one{sacha}")
    for key, entry in data.items():
        if key in objects or not (isinstance(entry, dict) and ":serialized:" in entry):
            continue
        if key in _DROPPED:
            objects[key] = None
            continue
        try:
            if key == "observation_space":
                objects[key] = _observation_space(entry)
                continue
            if key == "action_space":
                objects[key] = _action_space(entry)
                continue
            try:
                node = describe_pickle(base64.b64decode(str(entry[":serialized:"]).encode()))
            except (ValueError, binascii.Error) as error:
                raise _Refused(f"a pickle it cannot read ({error})") from None
            objects[key] = rebuild(node)
        except _Refused as refused:
            if key in _OPTIONAL:
                objects[key] = None
                continue
            raise UnsafeModelError(f"{label}: field {key!r} of the model's data is pickled and holds {refused}, which "
                                   "the safe loader does not run; pass trusted=True only if you trust the file "
                                   f"(or custom_objects={{{key!r}: ...}})") from None
    _check_sacha_policy(objects.get("policy_class"), data, label)
    buffer_class = objects.get("replay_buffer_class")
    if buffer_class is not None and not (isinstance(buffer_class, type) and issubclass(buffer_class, MultiAgentReplayBuffer)):
        raise UnsafeModelError(f"{label}: field 'replay_buffer_class' is {buffer_class!r}, not a MultiAgentReplayBuffer")
    for key in ("observation_space", "action_space"):
        if key not in objects and key not in data:
            raise ModelFileError(f"{label}: not an SB3 model zip (no {key!r})")
    return objects


@dataclass(frozen=True)
class ModelInfo:
    """What :func:`check_model_file` found: the file, its rebuilt fields (no weights loaded)."""

    path: str
    data: dict[str, Any]
    objects: dict[str, Any]

    @property
    def observation_space(self) -> spaces.Space:
        return typing.cast(spaces.Space, self.objects.get("observation_space", self.data.get("observation_space")))


def check_model_file(path: str | os.PathLike, provided: Iterable[str] = (), fields: bool = True) -> ModelInfo:
    """Check, without building the model or running anything from it, that ``path`` is a SACHA model zip the safe
    loader can load; :class:`ModelFileError` (one line naming the file) otherwise.

    :param provided: fields the caller will give (``custom_objects`` or keyword arguments of ``load``): not checked.
    :param fields: False checks only that the file is an SB3 zip of a SACHA model, not that every field has a recipe.
    """
    source, label = open_model(path)
    data = read_data(source, label)
    if not fields:
        reference = _policy_reference(data, label)
        if reference is None or not reference.module.startswith("sb3_sacha."):
            safe_custom_objects(data, label)  # the same message as a full check
        return ModelInfo(label, data, {})
    return ModelInfo(label, data, safe_custom_objects(data, label, dict.fromkeys(provided)))
