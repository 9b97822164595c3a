"""The experiment: the one schema's root, and its canonical plain form and hash."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import yaml
from pydantic import Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from dualtele.config.base import Q, Strict
from dualtele.config.blocks import Delays, Environment, Limits, Master, Output, Slave, Timing
from dualtele.config.network import Network, check_network
from dualtele.config.runtime import RerunCfg, Safety, Transport
from dualtele.config.schemes import SchemeBlocks, resolve_scheme, scheme_blocks, scheme_field
from dualtele.config.workspace import check_workspace
from dualtele.topology import channel

class Experiment(Strict):
    name: str = Q("experiment", "-", "a label")
    description: str = Q("", "-", "free text")
    timing: Timing = Field(default_factory=Timing)
    alpha: float = Q(0.5, "-", "dominance factor: authority of operator 1", ge=0, le=1)
    scheme: str = scheme_field()
    schemes: SchemeBlocks = Field(default_factory=SchemeBlocks, validate_default=True)
    delays: Delays = Field(default_factory=Delays)
    network: Network = Field(default_factory=Network)
    m1: Master = Field(default_factory=Master)
    m2: Master = Field(default_factory=Master)
    slave: Slave = Field(default_factory=Slave)
    env: Environment = Field(default_factory=Environment)
    limits: Limits = Field(default_factory=Limits)
    output: Output = Field(default_factory=Output)
    transport: Transport = Field(default_factory=Transport)
    rerun: RerunCfg = Field(default_factory=RerunCfg)
    safety: Safety = Field(default_factory=Safety)
    _base_dir: Path | None = PrivateAttr(None)
    _hash: str | None = PrivateAttr(None)         # the model is frozen: its hash, once computed

    @field_validator("scheme")
    @classmethod
    def _scheme(cls, v: str, info: ValidationInfo) -> str:
        return resolve_scheme(v, (info.context or {}).get("base_dir"))

    @field_validator("schemes", mode="before")
    @classmethod
    def _blocks(cls, v, info: ValidationInfo) -> SchemeBlocks:
        return scheme_blocks(v, info.data.get("scheme"))

    @model_validator(mode="after")
    def _workspace(self, info: ValidationInfo) -> "Experiment":
        check_workspace(self, (info.context or {}).get("base_dir"))   # CSV profiles are relative to the file
        check_network(self.network, (info.context or {}).get("base_dir"))
        real = [m for m in ("m1", "m2") if getattr(self, m).device.haptic]
        if self.slave.feedforward == "ideal" and real:
            raise ValueError(f"slave.feedforward 'ideal' feeds forward a simulated master's true acceleration, but "
                             f"{' and '.join(real)} {'is a' if len(real) == 1 else 'are'} real device"
                             f"{'' if len(real) == 1 else 's'} (device.driver "
                             f"{', '.join(getattr(self, m).device.driver for m in real)}): choose measured, kalman, "
                             f"predicted, notch or model")
        return self

    def hash(self) -> str:
        if self._hash is None:
            self._hash = config_hash(self)
        return self._hash

    def base_delay(self, sender: str, receiver: str) -> float:
        """A direction's base one-way delay [s], before any profile or jitter: its network
        link's `delay.base`, else the channel's entry in `delays`."""
        lk, _ = self.network.link(sender, receiver)
        if lk is not None and lk.delay.base is not None:
            return lk.delay.base
        return getattr(self.delays, channel(sender, receiver).name)

    def model_copy(self, *, update=None, deep: bool = False) -> "Experiment":
        out = super().model_copy(update=update, deep=deep)
        out._hash = None                          # an update changes the fields
        return out


def base_dir_of(cfg: Experiment) -> Path | None:
    return cfg._base_dir


def to_plain(cfg: Experiment) -> dict:
    return json.loads(cfg.model_dump_json())


def dump_yaml(cfg: Experiment) -> str:
    return yaml.safe_dump(to_plain(cfg), sort_keys=False)


def config_hash(cfg: Experiment) -> str:
    return hashlib.sha256(json.dumps(to_plain(cfg), sort_keys=True).encode()).hexdigest()[:16]
