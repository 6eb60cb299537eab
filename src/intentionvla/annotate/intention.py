"""Intention module: a 4-step intention chain and a one-sentence summary per instruction.

Steps: what is said, what is meant, which object serves it, where it should go.
Reasoners share one interface (:class:`Reasoner`):

- :class:`TemplateReasoner` writes the chain from the episode's task metadata (offline).
- :class:`OpenAIReasoner` asks an OpenAI-compatible chat endpoint (image + versioned
  prompt), validates the JSON reply against the prompt's schema, retries with
  exponential backoff, rate-limits, bounds in-flight requests and caches replies
  persistently keyed by (prompt version, model, image hash, instruction).
"""
from __future__ import annotations

import base64
import hashlib
import io
import json
import os
import random
import re
import threading
import time
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from intentionvla.core.grammar import humanize

STEP_NAMES = ("said", "meant", "object", "goal")
DEFAULT_PROMPT_VERSION = "intention_v1"
# Longest reply field accepted (where the prompt's schema sets no maxLength): the prompt
# asks for under 20 words; a runaway reply must not become a 2 MB training target.
MAX_FIELD_CHARS = 400


@dataclass(frozen=True)
class TaskContext:
    """What a reasoner sees of one episode. ``image``: first front frame (H, W, 3) uint8."""

    instruction: str
    target_object: str
    placement_object: str
    object_names: tuple[str, ...] = ()
    instruction_kind: str = "direct"
    relation: str = "on"
    image: np.ndarray | None = field(default=None, compare=False, repr=False)

    @classmethod
    def from_meta(cls, meta: dict, image: np.ndarray | None = None) -> "TaskContext":
        missing = [k for k in ("instruction", "target_object", "placement_object") if not meta.get(k)]
        if missing:
            raise ValueError(f"episode metadata lacks {missing} (see docs/annotation.md)")
        return cls(
            instruction=str(meta["instruction"]),
            target_object=str(meta["target_object"]),
            placement_object=str(meta["placement_object"]),
            object_names=tuple(meta.get("object_names") or ()),
            instruction_kind=str(meta.get("instruction_kind") or "direct"),
            relation=str(meta.get("relation") or relation_from_task_id(str(meta.get("task_id", "")))),
            image=image,
        )


def relation_from_task_id(task_id: str) -> str:
    """"phone_on_charger" -> "on", "marker_in_pencil_box" -> "in"; default "on"."""
    parts = task_id.lower().split("_")
    for word in ("in", "on", "into", "onto", "to", "near"):
        if word in parts[1:-1]:
            return word
    return "on"


@dataclass(frozen=True)
class IntentionChain:
    """The 4 steps (said, meant, object, goal), a summary and who produced them."""

    steps: tuple[str, str, str, str]
    summary: str
    reasoner: str
    prompt_version: str

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, obj: dict) -> "IntentionChain":
        return cls(tuple(obj["steps"]), obj["summary"], obj["reasoner"], obj["prompt_version"])


class Reasoner(Protocol):
    name: str  # e.g. "template" or "openai:gpt-4o"
    prompt_version: str
    calls: int  # requests sent (0 for offline reasoners)
    cache_hits: int

    def reason(self, ctx: TaskContext) -> IntentionChain: ...


# ----------------------------------------------------------------------------- offline


class TemplateReasoner:
    """Writes the chain from task metadata: no model, deterministic."""

    name = "template"
    prompt_version = "template_v1"

    def __init__(self) -> None:
        self.calls = 0
        self.cache_hits = 0

    def reason(self, ctx: TaskContext) -> IntentionChain:
        obj, place, rel = humanize(ctx.target_object), humanize(ctx.placement_object), ctx.relation
        meant = (f"The user asks to put the {obj} {rel} the {place}." if ctx.instruction_kind == "direct"
                 else f"The user needs the {obj} {rel} the {place}.")
        steps = (
            f'The user says: "{ctx.instruction}"',
            meant,
            f"The {obj} serves this intention.",
            f"The {obj} should go {rel} the {place}.",
        )
        return IntentionChain(steps, f"Put the {obj} {rel} the {place}.", self.name, self.prompt_version)


# ----------------------------------------------------------------------------- prompts


@dataclass(frozen=True)
class PromptTemplate:
    version: str
    template: str
    schema: dict

    def render(self, ctx: TaskContext) -> str:
        objects = ", ".join(humanize(n) for n in ctx.object_names) or "unknown"
        return self.template.format(instruction=ctx.instruction, objects=objects)


def load_prompt(version: str = DEFAULT_PROMPT_VERSION) -> PromptTemplate:
    """A packaged prompt (``annotate/prompts/<version>.json``) or a path to such a file."""
    path = Path(version)
    if path.suffix == ".json" and path.is_file():
        obj = json.loads(path.read_text())
    else:
        res = resources.files("intentionvla.annotate") / "prompts" / f"{version}.json"
        if not res.is_file():
            raise ValueError(f"unknown prompt version {version!r}")
        obj = json.loads(res.read_text())
    for spec in obj["schema"].get("properties", {}).values():  # every text field is bounded
        if spec.get("type") == "string":
            spec.setdefault("maxLength", MAX_FIELD_CHARS)
    return PromptTemplate(obj["version"], "\n".join(obj["template"]), obj["schema"])


_JSON_TYPES = {"object": dict, "array": list, "string": str, "number": (int, float),
               "integer": int, "boolean": bool}


def schema_errors(value: Any, schema: dict, where: str = "$") -> list[str]:
    """The JSON-schema subset our prompts use (type, required, properties, items,
    minLength, maxLength, additionalProperties=false). Returns human-readable errors."""
    kind = schema.get("type")
    wrong_type = kind and not isinstance(value, _JSON_TYPES[kind])
    if wrong_type or (kind in ("number", "integer") and isinstance(value, bool)):
        return [f"{where}: expected {kind}, got {type(value).__name__}"]
    errors = []
    if isinstance(value, str) and len(value.strip()) < schema.get("minLength", 0):
        errors.append(f"{where}: shorter than {schema['minLength']}")
    if isinstance(value, str) and len(value) > schema.get("maxLength", len(value)):
        errors.append(f"{where}: {len(value)} characters, longer than {schema['maxLength']}")
    if isinstance(value, dict):
        errors += [f"{where}: missing {k!r}" for k in schema.get("required", ()) if k not in value]
        props = schema.get("properties", {})
        for k, sub in props.items():
            if k in value:
                errors += schema_errors(value[k], sub, f"{where}.{k}")
        if schema.get("additionalProperties") is False:
            errors += [f"{where}: unexpected {k!r}" for k in value if k not in props]
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            errors += schema_errors(item, schema["items"], f"{where}[{i}]")
    return errors


# Chat-template markup of the Qwen family (<|image_pad|>, <|im_end|>, ...): in a training
# target it would be read as the real marker, so replies are cleaned of it.
_SPECIAL_TOKEN = re.compile(r"<\|[^<>|]*\|>")


def clean_reply(reply: Any) -> Any:
    """A reply with every string field stripped of special-token markup and of repeated
    whitespace (checked against the schema afterwards: a field that was only markup is
    then empty)."""
    if not isinstance(reply, dict):
        return reply
    return {k: " ".join(_SPECIAL_TOKEN.sub(" ", v).split()) if isinstance(v, str) else v
            for k, v in reply.items()}


# ----------------------------------------------------------------------------- plumbing


def image_hash(image: np.ndarray | None) -> str:
    if image is None:
        return "none"
    image = np.ascontiguousarray(image)
    return hashlib.sha256(str(image.shape).encode() + image.tobytes()).hexdigest()[:32]


def image_data_url(image: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


class ResponseCache:
    """Persistent reply cache: JSON lines ``{"key", "reply"}``, one ``write`` + fsync per
    entry under a lock, so a crash loses at most a partial last line (ignored on load)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._entries: dict[str, dict] = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    entry = json.loads(line)
                    self._entries[entry["key"]] = entry["reply"]
                except (json.JSONDecodeError, KeyError, TypeError):
                    continue  # a torn last line from an interrupted run

    @staticmethod
    def key(prompt_version: str, model: str, img_hash: str, instruction: str) -> str:
        return hashlib.sha256(json.dumps([prompt_version, model, img_hash, instruction]).encode()).hexdigest()

    def get(self, key: str) -> dict | None:
        with self._lock:
            return self._entries.get(key)

    def put(self, key: str, reply: dict) -> None:
        """Store `reply` (a new line for a key replaces the older one: the last line wins)."""
        line = json.dumps({"key": key, "reply": reply}) + "\n"
        with self._lock:
            if self._entries.get(key) == reply:
                return
            # Start on a fresh line if a previous run left a torn one.
            if self.path.exists() and self.path.stat().st_size:
                with open(self.path, "rb") as f:
                    f.seek(-1, os.SEEK_END)
                    if f.read(1) != b"\n":
                        line = "\n" + line
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
            self._entries[key] = reply

    def __len__(self) -> int:
        return len(self._entries)


class RateLimiter:
    """At most ``rate`` request starts per second across threads (None = unlimited)."""

    def __init__(self, rate: float | None):
        self.interval = 0.0 if not rate else 1.0 / rate
        self._next = 0.0
        self._lock = threading.Lock()

    def wait(self) -> None:
        if not self.interval:
            return
        with self._lock:
            now = time.monotonic()
            start = max(now, self._next)
            self._next = start + self.interval
        time.sleep(max(0.0, start - now))


class MalformedReply(ValueError):
    """The reply was not JSON or did not match the prompt's schema."""


class ReasonerError(RuntimeError):
    """All retries failed."""


# ----------------------------------------------------------------------------- OpenAI


class OpenAIReasoner:
    """OpenAI-compatible chat client (GPT-4o in the paper; any compatible server works)."""

    def __init__(self, base_url: str | None, model: str, api_key: str | None = None,
                 prompt_version: str = DEFAULT_PROMPT_VERSION, cache: ResponseCache | None = None,
                 timeout: float = 60.0, max_retries: int = 5, backoff: float = 1.0,
                 max_backoff: float = 30.0, rate_limit: float | None = None,
                 max_in_flight: int = 4, json_mode: bool = True, temperature: float = 0.0):
        import openai

        self._openai = openai
        self.client = openai.OpenAI(base_url=base_url, api_key=api_key or "unused",
                                    timeout=timeout, max_retries=0)
        self.model = model
        self.prompt = load_prompt(prompt_version)
        self.prompt_version = self.prompt.version
        self.name = f"openai:{model}"
        self.cache = cache
        self.max_retries, self.backoff, self.max_backoff = max_retries, backoff, max_backoff
        self.rate_limiter = RateLimiter(rate_limit)
        self._in_flight = threading.BoundedSemaphore(max(1, max_in_flight))
        self.json_mode, self.temperature = json_mode, temperature
        self._stats_lock = threading.Lock()
        self.calls = self.cache_hits = self.retries = 0

    def _count(self, attr: str) -> None:
        with self._stats_lock:
            setattr(self, attr, getattr(self, attr) + 1)

    def _messages(self, ctx: TaskContext) -> list[dict]:
        content: list[dict] = [{"type": "text", "text": self.prompt.render(ctx)}]
        if ctx.image is not None:
            content.append({"type": "image_url", "image_url": {"url": image_data_url(ctx.image)}})
        return [{"role": "user", "content": content}]

    def _parse(self, text: str | None) -> dict:
        text = (text or "").strip()
        if text.startswith("```"):  # tolerate a fenced reply
            text = text.strip("`").removeprefix("json").strip()
        try:
            reply = json.loads(text)
        except json.JSONDecodeError as exc:
            raise MalformedReply(f"reply is not JSON: {exc}") from None
        return self.validated(reply)

    def validated(self, reply: Any) -> dict:
        """`reply` cleaned (`clean_reply`) and checked against the prompt's schema (fresh
        and cached replies alike); MalformedReply when it does not fit."""
        reply = clean_reply(reply)
        errors = schema_errors(reply, self.prompt.schema)
        if errors:
            raise MalformedReply("reply does not match the schema: " + "; ".join(errors[:5]))
        return reply

    def _request(self, ctx: TaskContext) -> dict:
        retryable = (self._openai.APITimeoutError, self._openai.APIConnectionError,
                     self._openai.RateLimitError, self._openai.InternalServerError, MalformedReply)
        extra = {"response_format": {"type": "json_object"}} if self.json_mode else {}
        last: Exception | None = None
        for attempt in range(self.max_retries + 1):
            if attempt:
                self._count("retries")
                delay = min(self.max_backoff, self.backoff * 2 ** (attempt - 1))
                time.sleep(delay * (0.5 + 0.5 * random.random()))
            self.rate_limiter.wait()
            self._count("calls")
            try:
                with self._in_flight:
                    resp = self.client.chat.completions.create(
                        model=self.model, messages=self._messages(ctx),
                        temperature=self.temperature, **extra)
                return self._parse(resp.choices[0].message.content)
            except retryable as exc:
                last = exc
            except (json.JSONDecodeError, self._openai.APIResponseValidationError) as exc:
                last = MalformedReply(f"the endpoint sent a body that is not a chat completion: {exc}")
            except (AttributeError, IndexError, TypeError) as exc:  # a reply without choices
                last = MalformedReply(f"unexpected reply shape: {exc}")
            except self._openai.APIStatusError as exc:  # 401, 403, 404, ...: retrying cannot help
                hint = " (check the key: annotate --api-key-env)" if exc.status_code in (401, 403) else ""
                raise ReasonerError(f"{self.name}: the endpoint refused the request with HTTP "
                                    f"{exc.status_code}: {exc.message}{hint}") from None
        raise ReasonerError(f"{self.name}: gave up after {self.max_retries + 1} attempts: {last}")

    def reason(self, ctx: TaskContext) -> IntentionChain:
        key = ResponseCache.key(self.prompt_version, self.model, image_hash(ctx.image), ctx.instruction)
        reply = self.cache.get(key) if self.cache is not None else None
        if reply is not None:
            try:
                reply = self.validated(reply)
                self._count("cache_hits")
            except MalformedReply:  # an edited or older entry: ask again, and replace it
                reply = None
        if reply is None:
            reply = self._request(ctx)
            if self.cache is not None:
                self.cache.put(key, reply)
        return IntentionChain(tuple(reply[k] for k in STEP_NAMES), reply["summary"], self.name,
                              self.prompt_version)


def make_reasoner(name: str, *, base_url: str | None = None, model: str | None = None,
                  api_key: str | None = None, cache_path: str | Path | None = None,
                  **kwargs) -> Reasoner:
    """``template`` or ``openai`` (needs ``model``; ``base_url`` defaults to OpenAI's)."""
    if name == "template":
        return TemplateReasoner()
    if name == "openai":
        if not model:
            raise ValueError("--reasoner openai needs --model NAME")
        cache = ResponseCache(cache_path) if cache_path else None
        return OpenAIReasoner(base_url, model, api_key, cache=cache, **kwargs)
    raise ValueError(f"unknown reasoner {name!r} (choose template or openai)")
