"""Model weights from the Hugging Face hub: cache first, the network once with a short timeout, errors
that say what to do.

transformers' own loaders retry an unreachable hub five times (~30 s on a robot without network) before
failing; we look in the local cache first (no network at all when the weights are there), and only
when they are not, try the hub's host once with a 2 s limit (DNS included) before reporting.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
from pathlib import Path
from urllib.parse import urlparse

_TRUE = ("1", "true", "yes", "on")


class WeightsNotFoundError(FileNotFoundError):
    """A checkpoint is neither a usable local folder nor in the cache, and cannot be downloaded now."""


def offline_from_env() -> bool:
    """HF_HUB_OFFLINE / TRANSFORMERS_OFFLINE set: nothing may be fetched."""
    return any(os.environ.get(k, "0").lower() in _TRUE for k in ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE"))


def endpoint() -> str:
    return os.environ.get("HF_ENDPOINT", "https://huggingface.co").rstrip("/")


def cache_dir() -> str:
    from huggingface_hub import constants

    return str(constants.HF_HUB_CACHE)


def is_cached(model_id: str, filename: str = "config.json") -> bool:
    """The hub checkpoint's ``filename`` is in the local cache (no network)."""
    from huggingface_hub import try_to_load_from_cache

    try:
        found = try_to_load_from_cache(model_id, filename)
    except ValueError:  # not a valid repo id
        return False
    return isinstance(found, str)


def hub_reachable(timeout_s: float = 2.0) -> bool:
    """One TCP connection to the hub's host within ``timeout_s`` (name lookup included)."""
    url = urlparse(endpoint())
    host, port = url.hostname or "huggingface.co", url.port or (443 if url.scheme == "https" else 80)
    ok: list[bool] = []

    def probe() -> None:
        try:
            with socket.create_connection((host, port), timeout=timeout_s):
                ok.append(True)
        except OSError:
            pass

    thread = threading.Thread(target=probe, daemon=True)  # getaddrinfo ignores socket timeouts
    thread.start()
    thread.join(timeout_s)
    return bool(ok)


def how_to_get(model_id: str, *, what: str, flag: str, without: str, reason: str) -> str:
    """The one message for missing weights: what failed, how to download, how to run without."""
    return (
        f"{what}: cannot load weights {model_id!r}: {reason}. Download them once while online with "
        f"`hf download {model_id}` (then set HF_HUB_OFFLINE=1 so runs never touch the network), or pass a "
        f"local folder in transformers format (config.json + *.safetensors) with {flag}. "
        f"To run without weights: {without}."
    )


def looks_like_path(model_id: str) -> bool:
    return model_id.startswith(("/", "./", "../", "~", ".\\")) or Path(model_id).expanduser().exists()


def check_hub_weights(
    model_id: str,
    *,
    what: str,
    flag: str,
    without: str,
    local_files_only: bool | None = None,
    timeout_s: float = 2.0,
) -> bool:
    """Decide how to load a hub checkpoint; returns ``local_files_only`` for ``from_pretrained``.

    Cached: True (load from the cache, no network). Not cached: an immediate error when offline
    (``local_files_only`` or HF_HUB_OFFLINE), an error within ``timeout_s`` when the hub cannot be
    reached, else False after saying on stderr what is downloaded from where.
    """
    if is_cached(model_id):
        return True
    offline = offline_from_env() if local_files_only is None else local_files_only
    why = None
    if offline:
        off = "local_files_only=True" if local_files_only else "HF_HUB_OFFLINE/TRANSFORMERS_OFFLINE is set"
        why = f"downloads are off ({off})"
    elif not hub_reachable(timeout_s):
        why = f"{endpoint()} cannot be reached"
    if why is not None:
        reason = f"not in the local cache ({cache_dir()}) and {why}"
        raise WeightsNotFoundError(how_to_get(model_id, what=what, flag=flag, without=without, reason=reason))
    print(f"{what}: downloading {model_id!r} from {endpoint()} into {cache_dir()}", file=sys.stderr)
    return False
