"""The meta-prior policies by name (``torobo_sim.pvrnn.regulator`` implements them, the runner
records one in each log, analysis groups logs by them), and ``learned:PATH`` policy files."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from torobo_sim.errors import UserError

POLICIES = ("adaptive", "fixed-high", "fixed-low", "graded")
STUDY_POLICIES = ("adaptive", "fixed-high", "fixed-low")  # the study's design; the rest is extra


# ``learned:PATH``: a policy file (written by ``torobo-sim learn-policy``, docs/learned_policy.md):
# the adaptive rule with the regulation values the file holds, in place of the task file's.
LEARNED_PREFIX = "learned:"
POLICY_FILE_FORMAT = "torobo_sim.learned_policy/1"


def is_learned(policy: str) -> bool:
    """A policy file, as given (``learned:PATH``) or as logged (``learned:NAME``)."""
    return str(policy).startswith(LEARNED_PREFIX)


def policy_file(policy: str) -> Path:
    """The file of ``learned:PATH``."""
    return Path(policy[len(LEARNED_PREFIX):])


# The [regulation] values a policy file sets (the family ``learn-policy`` searches).
LEARNED_FIELDS = ("thr_high", "thr_low", "temp", "slope_gain", "slope_steps")
PROVENANCE_FIELDS = ("task", "objective", "lambda", "training_seeds", "models", "budget", "optimizer",
                     "seed", "version")


@dataclass(frozen=True)
class PolicySpec:
    """A policy as a run uses it: ``name`` (as logged), ``rule`` (the regulator's policy, one of
    POLICIES), ``regulation`` (values that replace the task's), and, for a policy file, its
    text and sha256."""
    name: str
    rule: str
    regulation: dict = field(default_factory=dict)
    file_text: str | None = None
    file_sha256: str | None = None


def resolve_policy(policy: str) -> PolicySpec:
    """One of POLICIES, or ``learned:PATH`` read and checked (a one-line UserError naming the
    file and the field)."""
    if policy in POLICIES:
        return PolicySpec(name=policy, rule=policy)
    if not isinstance(policy, str) or not policy.startswith(LEARNED_PREFIX):
        raise UserError(f"unknown policy {policy!r}: expected one of {', '.join(POLICIES)} or learned:PATH")
    path = policy_file(policy)
    try:
        raw = path.read_bytes()
        doc = json.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: no such policy file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{path}: not a readable JSON policy file: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != POLICY_FILE_FORMAT:
        raise UserError(f"{path}: field 'format' must be {POLICY_FILE_FORMAT!r}")
    reg, prov = doc.get("regulation"), doc.get("provenance")
    if not isinstance(reg, dict) or not reg:
        raise UserError(f"{path}: field 'regulation' must be a table of {', '.join(LEARNED_FIELDS)}")
    unknown = sorted(set(reg) - set(LEARNED_FIELDS))
    if unknown:
        raise UserError(f"{path}: regulation.{unknown[0]}: not a learnable field ({', '.join(LEARNED_FIELDS)})")
    if not isinstance(prov, dict):
        raise UserError(f"{path}: field 'provenance' missing")
    missing = [k for k in PROVENANCE_FIELDS if k not in prov]
    if missing:
        raise UserError(f"{path}: provenance.{missing[0]} missing")
    return PolicySpec(name=LEARNED_PREFIX + path.stem, rule="adaptive", regulation=dict(reg),
                      file_text=raw.decode("utf-8"), file_sha256=hashlib.sha256(raw).hexdigest())


def policy_identity(policy: str) -> str:
    """What names a policy in a run's key: its name, or, for a policy file, its logged name and
    the file's sha256 (never its path, so a run keeps its key wherever the file is)."""
    spec = resolve_policy(policy)
    return spec.name if spec.file_sha256 is None else f"{spec.name}@{spec.file_sha256}"


def policy_label(policy: str) -> str:
    """A policy as a file-name part: its name, ``learned-NAME`` for a policy file."""
    return resolve_policy(policy).name.replace(":", "-")
