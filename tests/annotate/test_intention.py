"""Reasoners: the template chain, schema validation, the response cache, and the OpenAI
client against a local OpenAI-compatible server with injected faults."""
import json
import threading
import time

import numpy as np
import pytest

from intentionvla.annotate.intention import (
    IntentionChain, OpenAIReasoner, RateLimiter, ReasonerError, ResponseCache, TaskContext,
    TemplateReasoner, load_prompt, relation_from_task_id, schema_errors)

from fake_openai import GOOD_REPLY, FakeOpenAI

IMAGE = np.random.default_rng(0).integers(0, 255, (16, 16, 3), dtype=np.uint8)
CTX = TaskContext("I want to call my friend", "phone", "hand", ("phone", "rag", "cup"),
                  instruction_kind="intention", relation="in", image=IMAGE)


def reasoner(server, tmp_path=None, **kw):
    cache = ResponseCache(tmp_path / "cache.jsonl") if tmp_path else None
    kw = {"timeout": 0.3, "max_retries": 6, "backoff": 0.01, "max_backoff": 0.02, **kw}
    return OpenAIReasoner(server.base_url, "fake-4o", "sk-test", cache=cache, **kw)


def test_template_chain_from_metadata():
    meta = {"instruction": "My phone is out of battery", "target_object": "phone",
            "placement_object": "charger", "task_id": "phone_on_charger", "instruction_kind": "intention"}
    chain = TemplateReasoner().reason(TaskContext.from_meta(meta))
    assert len(chain.steps) == 4 and chain.reasoner == "template"
    assert "My phone is out of battery" in chain.steps[0]
    assert chain.steps[2] == "The phone serves this intention."
    assert chain.steps[3] == "The phone should go on the charger."
    assert chain.summary == "Put the phone on the charger."
    assert IntentionChain.from_json(json.loads(json.dumps(chain.to_json()))) == chain


def test_metadata_errors_are_precise():
    with pytest.raises(ValueError, match="placement_object"):
        TaskContext.from_meta({"instruction": "x", "target_object": "phone"})
    assert relation_from_task_id("marker_in_pencil_box") == "in"
    assert relation_from_task_id("pick_phone") == "on"


def test_schema_validator():
    schema = load_prompt("intention_v1").schema
    assert schema_errors(GOOD_REPLY, schema) == []
    errors = schema_errors({"said": "x", "meant": 3}, schema)
    assert any("meant" in e and "string" in e for e in errors)
    assert any("missing 'summary'" in e for e in errors)
    assert schema_errors([1], schema) == ["$: expected object, got list"]


def test_openai_success_sends_image_and_versioned_prompt():
    with FakeOpenAI() as server:
        r = reasoner(server)
        chain = r.reason(CTX)
    assert chain.steps == tuple(GOOD_REPLY[k] for k in ("said", "meant", "object", "goal"))
    assert chain.reasoner == "openai:fake-4o" and chain.prompt_version == "intention_v1"
    content = server.requests[0]["messages"][0]["content"]
    assert CTX.instruction in content[0]["text"] and "phone, rag, cup" in content[0]["text"]
    assert content[1]["image_url"]["url"].startswith("data:image/png;base64,")
    assert r.calls == 1 and r.retries == 0


@pytest.mark.parametrize("fault", ["timeout", "429", "500", "malformed", "wrong_schema"])
def test_openai_retries_each_fault(fault):
    with FakeOpenAI(faults=[fault, fault]) as server:
        r = reasoner(server)
        chain = r.reason(CTX)
    assert chain.summary == GOOD_REPLY["summary"]
    assert r.calls == 3 and r.retries == 2


def test_openai_gives_up_with_clear_error():
    with FakeOpenAI(faults=["500"] * 10) as server:
        r = reasoner(server, max_retries=2)
        with pytest.raises(ReasonerError, match="gave up after 3 attempts"):
            r.reason(CTX)
    assert len(server.requests) == 3


def test_cache_hits_persist_and_survive_torn_line(tmp_path):
    with FakeOpenAI() as server:
        first = reasoner(server, tmp_path).reason(CTX)
        with open(tmp_path / "cache.jsonl", "a") as f:
            f.write('{"key": "torn')  # an interrupted write
        again = reasoner(server, tmp_path)  # a new process would load the same file
        assert again.reason(CTX) == first
        assert again.cache_hits == 1 and again.calls == 0
        # A different image or instruction is a different key.
        other = TaskContext(CTX.instruction, "phone", "hand", image=IMAGE[::-1].copy())
        again.reason(other)
        assert again.calls == 1
    assert len(server.requests) == 2
    assert len(ResponseCache(tmp_path / "cache.jsonl")) == 2


def test_in_flight_bound_and_rate_limit():
    # 0.2 s a reply (and a client timeout far above it): six requests overlap even on a
    # loaded machine, so the bound is what limits them, and none times out waiting its turn
    with FakeOpenAI(latency=0.2) as server:
        r = reasoner(server, max_in_flight=2, timeout=10.0)
        ctxs = [TaskContext(f"instruction {i}", "phone", "hand", image=IMAGE) for i in range(6)]
        threads = [threading.Thread(target=r.reason, args=(c,)) for c in ctxs]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert r.calls == 6 and server.max_concurrent == 2
    limiter, t0 = RateLimiter(20.0), time.monotonic()
    for _ in range(5):
        limiter.wait()
    assert time.monotonic() - t0 >= 4 / 20.0 - 0.01
