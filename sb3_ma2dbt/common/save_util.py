"""Refusing a zip saved by another algorithm (loading it would silently run the wrong algorithm), policy-only zips
(:func:`save_policy_only`: no optimizer state, for shipping trained agents), and atomic writes.

Every algorithm of this package stores ``algorithm_class`` (``"module.ClassName"``) in its zip's data;
``load`` compares it with the loading class first (``docs/sb3_integration.md``, "SB3 extension
points"). :func:`write_atomic` writes a file that readers see whole or not at all; :func:`write_page` is it for a
results page (its folder made first), the last step of every benchmark.
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import uuid
import zipfile
from typing import Any

import torch as th


__all__ = [
    "SAVED_WITHOUT",
    "TMP_MARK",
    "RefuseForeignZips",
    "as_zip_path",
    "check_saved_algorithm",
    "save_policy_only",
    "saved_algorithm",
    "saved_value",
    "write_atomic",
    "write_page",
]


def saved_algorithm(path: Any) -> str | None:
    """The algorithm class recorded in an SB3 zip (None when the zip records none).

    :param path: path or file-like object of the zip
    :return: ``"module.ClassName"`` or a description of the saving algorithm's policy, or None
    """
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data").decode())
    except (KeyError, OSError, zipfile.BadZipFile, ValueError):
        return None
    finally:
        if hasattr(path, "seek"):
            path.seek(0)
    if "algorithm_class" in data:
        return str(data["algorithm_class"])
    policy = data.get("policy_class", {})
    module = policy.get("__module__", "?") if isinstance(policy, dict) else "?"
    return f"another algorithm (its policy class comes from {module})"


def as_zip_path(path: Any) -> Any:
    """SB3 appends ``.zip`` to a path without a suffix; do the same when peeking into it."""
    if isinstance(path, (str, pathlib.Path)):
        p = pathlib.Path(path)
        if not p.exists() and p.with_suffix(".zip").exists():
            return p.with_suffix(".zip")
    return path


def check_saved_algorithm(cls: type, path: Any) -> None:
    """Raise a ValueError unless the zip at ``path`` was saved by ``cls``.

    :param cls: the loading algorithm class
    :param path: the zip (path or file-like)
    :raises FileNotFoundError: when ``path`` names no file (neither as given nor with ``.zip`` appended)
    """
    path_or_file = as_zip_path(path)
    if isinstance(path_or_file, (str, pathlib.Path)) and not pathlib.Path(path_or_file).is_file():
        raise FileNotFoundError(f"No such model zip: {path!s}" + ("" if str(path).endswith(".zip") else " (nor with .zip)"))
    saved = saved_algorithm(path_or_file)
    expected = f"{cls.__module__}.{cls.__qualname__}"
    if saved != expected:
        raise ValueError(
            f"{path!s} was saved by {saved or 'an unknown program (no SB3 zip data)'}, not by {expected}; "
            "load it with that algorithm's class."
        )


def saved_value(path: Any, key: str, default: Any) -> Any:
    """A JSON-stored attribute of an SB3 zip (``default`` when it is absent or not plain JSON).

    :param path: the zip (path or file-like)
    :param key: the attribute's name
    :param default: the value when the zip has none
    :return: the saved value
    """
    zip_path = as_zip_path(path)
    try:
        with zipfile.ZipFile(zip_path) as archive:
            data = json.loads(archive.read("data").decode())
    except (KeyError, OSError, zipfile.BadZipFile, ValueError):
        return default
    finally:
        if hasattr(zip_path, "seek"):
            zip_path.seek(0)
    value = data.get(key, default)
    return default if isinstance(value, dict) and ":serialized:" in value else value


class RefuseForeignZips:
    """Mixin for SB3 algorithms (list it before the SB3 base class): ``load`` refuses another algorithm's zip.

    The algorithm stores ``self.algorithm_class = "module.ClassName"`` in its constructor, which SB3 saves in
    the zip's data.
    """

    @classmethod
    def load(  # type: ignore[no-untyped-def]
        cls,
        path: Any,
        env: Any = None,
        device: Any = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ):
        """Load a zip saved by this algorithm class; a zip of another algorithm is refused with a clear error.

        :param path: the zip (path or file-like)
        :param env: the env to attach (optional)
        :param device: torch device
        :param custom_objects: objects replacing saved ones (SB3's ``load``)
        :param print_system_info: print the saving and loading systems' versions
        :param force_reset: reset the env before the next ``learn``
        :param kwargs: attributes to overwrite on the loaded model
        :return: the model
        """
        check_saved_algorithm(cls, path)
        model = super().load(  # type: ignore[misc]
            path,
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
        _pop_saved_without(model)
        return model

    def set_parameters(  # type: ignore[no-untyped-def]
        self,
        load_path_or_dict: Any,
        exact_match: bool = True,
        device: Any = "auto",
    ) -> None:
        """SB3's ``set_parameters``; a policy-only zip (:func:`save_policy_only`) may lack its optimizers' states.

        Those optimizers keep their fresh state (continued training restarts Adam's moments); any other missing
        or unknown state dict is still an error.

        :param load_path_or_dict: the zip, or a dict of state dicts
        :param exact_match: require every state dict the algorithm saves (less the ones the zip says it lacks)
        :param device: torch device
        """
        without = set(getattr(self, SAVED_WITHOUT, None) or ())
        if not (without and exact_match and isinstance(load_path_or_dict, dict)):
            super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)  # type: ignore[misc]
            return
        expected = set(self._get_torch_save_params()[0]) - without  # type: ignore[attr-defined]
        if set(load_path_or_dict) != expected:
            # a RuntimeError, not SB3's ValueError: SB3's load answers a ValueError by reading "policy.optimizer"
            raise RuntimeError(
                f"This policy-only zip holds the state dicts {sorted(load_path_or_dict)}, expected {sorted(expected)} "
                f"(all but {sorted(without)})."
            )
        super().set_parameters(load_path_or_dict, exact_match=False, device=device)  # type: ignore[misc]

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), SAVED_WITHOUT]  # type: ignore[misc]


def save_policy_only(model: Any, path: str | os.PathLike[str], float16: bool = False) -> pathlib.Path:
    """Save ``model`` as an SB3 zip without its optimizers' states, written atomically; its class's ``load`` reads it.

    Adam keeps two moments per weight, so a full zip is about three times its weights. This one holds the
    weights (and buffers) only, for shipping a trained agent: ``predict`` acts exactly as the saved model did
    (with ``float16=False``), and ``learn`` goes on from fresh optimizer states.

    :param model: a model of an algorithm whose ``load`` is :class:`RefuseForeignZips`'s
    :param path: the zip to write (``.zip`` appended when it has no suffix, as SB3 does)
    :param float16: store the floating-point *parameters* as float16 (buffers such as running statistics stay
        as they are); loading casts them back to the model's dtype, so ``predict`` sees weights rounded to
        11 significant bits: a different, if close, policy, to be evaluated as saved
    :return: the zip's path
    :raises TypeError: for a model whose ``load`` would not accept the missing optimizer states
    """
    if not isinstance(model, RefuseForeignZips):
        raise TypeError(f"{type(model).__qualname__}.load cannot read a policy-only zip; save it with model.save().")
    path = pathlib.Path(path)
    if not path.suffix:
        path = path.with_suffix(".zip")
    names = model._get_torch_save_params()[0]
    dropped = [name for name in names if isinstance(_attribute(model, name), th.optim.Optimizer)]
    full = io.BytesIO()
    model.save(full)
    out = io.BytesIO()
    with zipfile.ZipFile(full) as source, zipfile.ZipFile(out, mode="w") as dest:
        for item in source.infolist():
            name = item.filename
            if name.endswith(".pth") and name[: -len(".pth")] in dropped:
                continue
            content = source.read(name)
            if name == "data":
                data = json.loads(content.decode())
                data[SAVED_WITHOUT] = dropped
                content = json.dumps(data, indent=4).encode()
            elif float16 and name.endswith(".pth") and name[: -len(".pth")] in names:
                content = _half_parameters(_attribute(model, name[: -len(".pth")]), content)
            dest.writestr(item, content)
    write_atomic(path, out.getvalue())
    return path


def _attribute(model: Any, name: str) -> Any:
    """``model.a.b`` for ``name = "a.b"``."""
    for part in name.split("."):
        model = getattr(model, part)
    return model


def _half_parameters(module: th.nn.Module, content: bytes) -> bytes:
    """A saved state dict with ``module``'s floating-point parameters as float16 (buffers untouched)."""
    state = th.load(io.BytesIO(content), map_location="cpu", weights_only=True)
    parameters = {name for name, _ in module.named_parameters()}
    half = {k: (v.half() if k in parameters and v.is_floating_point() else v) for k, v in state.items()}
    buffer = io.BytesIO()
    th.save(half, buffer)
    return buffer.getvalue()


#: The key, in a policy-only zip's data, of the state dicts it was saved without (:func:`save_policy_only`).
SAVED_WITHOUT = "saved_without"


def _pop_saved_without(model: Any) -> None:
    """Forget the loaded zip's :data:`SAVED_WITHOUT` (a later ``save`` writes every state dict again)."""
    model.__dict__.pop(SAVED_WITHOUT, None)


#: The mark in the name of a file being written (a reader that finds one knows it is partial).
TMP_MARK = ".tmp-"


def write_atomic(path: pathlib.Path, text: str | bytes) -> None:
    """Write a file so that readers see the old one or the whole new one, never a part.

    A failed write leaves the old file as it was and removes its partial copy.

    :param path: the file (its folder must exist)
    :param text: its content: text, or bytes (written as they are)
    """
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "wb" if isinstance(text, bytes) else "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_page(out: str | os.PathLike[str], text: str) -> pathlib.Path:
    """Write a results page (Markdown, JSON, ...) atomically, making its folder first.

    :param out: the page's path (missing parent folders are made)
    :param text: its content
    :return: the page's path
    """
    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, text)
    return out
