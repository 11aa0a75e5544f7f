"""Service settings, every one from an environment variable ``THERMOPT_<NAME>`` (listed in README)."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings"]


class Settings(BaseSettings):
    """What an operator can set; the defaults serve the dashboard on 127.0.0.1:8000 with demo data."""

    model_config = SettingsConfigDict(env_prefix="THERMOPT_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    data_dir: Path = Path("data")
    api_token: str | None = None  # when set, every write needs ``Authorization: Bearer <token>``
    max_workers: int = Field(2, ge=1, le=64)  # jobs running at once; more are queued
    max_body_bytes: int = Field(32 * 1024 * 1024, ge=1024)  # a measured cycle is ~1 MB of JSON
    seed_demo: bool = True  # first start: the Rx90, its identified model, the built-in tasks
    demo_job: bool = False  # first start also queues a short optimisation to look at (make serve sets it)
    viewer_enabled: bool = True
    # OPC UA server for SCADA/PLCs (server/opcua.py), e.g. opc.tcp://0.0.0.0:4840/thermopt/; unset: off.
    opcua_endpoint: str | None = None
    viewer_host: str = "127.0.0.1"
    viewer_port: int = Field(8080, ge=0, le=65535)
    # The address a browser reaches the viewer at; default http://<viewer_host>:<port>.
    viewer_public_url: str | None = None
    executor: Literal["local", "dask", "ray"] = "local"
    executor_address: str | None = None
    web_dir: Path | None = None  # the dashboard's files; default: the ones installed with the package
    log_level: Literal["critical", "error", "warning", "info", "debug"] = "info"
    # Host headers answered (DNS rebinding): comma-separated; default the bind address and localhost.
    allowed_hosts: str | None = None
    # Origins besides the service's own allowed to send state-changing requests (a proxy, a SCADA UI).
    allowed_origins: str = ""
    # Longest wait of a request for the store (a lock, a frozen disk) before it answers 503.
    store_timeout_s: float = Field(5.0, gt=0, le=300)

    @property
    def database_path(self) -> Path:
        return self.data_dir / "thermopt.db"

    def host_names(self) -> list[str]:
        """THERMOPT_ALLOWED_HOSTS, or the bind address and the local machine's names."""
        if self.allowed_hosts:
            return [h.strip() for h in self.allowed_hosts.split(",") if h.strip()]
        names = ["127.0.0.1", "localhost", "::1", "[::1]"]
        if self.host in ("0.0.0.0", "::"):  # serving other machines: this machine's own names
            names += _machine_names()
        elif self.host not in names:
            names.append(self.host)
        return names

    def origin_list(self) -> list[str]:
        return [o.strip().rstrip("/") for o in self.allowed_origins.split(",") if o.strip()]


def _machine_names() -> list[str]:
    """The hostname, its FQDN and the addresses they resolve to (what a browser types to reach us)."""
    names = {socket.gethostname(), socket.getfqdn()}
    for name in list(names):
        try:
            names |= {str(info[4][0]) for info in socket.getaddrinfo(name, None)}
        except OSError:
            pass
    return sorted(n for n in names if n)
