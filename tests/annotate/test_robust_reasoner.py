"""Robustness of the reasoner (issue 12, item 3): one bad reply must not poison training.
Replies are cleaned of special tokens and length-limited, cached replies are validated
like fresh ones, a 200 reply whose body is not JSON is retried, and an endpoint that
refuses (401) is one clear error. A local 127.0.0.1 OpenAI-compatible server injects
the faults."""
import json

import numpy as np
import pytest

from intentionvla.annotate.intention import (
    MAX_FIELD_CHARS, OpenAIReasoner, ReasonerError, ResponseCache, TaskContext, clean_reply, load_prompt,
    schema_errors)

from fake_openai import GOOD_REPLY, FakeOpenAI

CTX = TaskContext("I want to call my friend", "phone", "hand", ("phone", "cup"),
                  image=np.zeros((8, 8, 3), np.uint8))


def reasoner(server, tmp_path=None, **kw):
    cache = ResponseCache(tmp_path / "cache.jsonl") if tmp_path else None
    kw = {"timeout": 0.5, "max_retries": 3, "backoff": 0.01, "max_backoff": 0.02, **kw}
    return OpenAIReasoner(server.base_url, "fake-4o", "sk-test", cache=cache, **kw)


def test_special_tokens_are_cleaned_from_replies():
    with FakeOpenAI(faults=["special_token"]) as server:
        chain = reasoner(server).reason(CTX)
    assert chain.summary == "Put the phone."
    assert clean_reply({"summary": "<|im_end|>"}) == {"summary": ""}  # then refused: shorter than 1
    assert schema_errors(clean_reply({**GOOD_REPLY, "goal": "<|image_pad|>"}), load_prompt().schema)


def test_a_huge_reply_is_refused_and_retried():
    with FakeOpenAI(faults=["huge"]) as server:
        r = reasoner(server)
        chain = r.reason(CTX)
    assert chain.summary == GOOD_REPLY["summary"] and r.retries == 1
    assert load_prompt().schema["properties"]["summary"]["maxLength"] == MAX_FIELD_CHARS


def test_a_200_reply_that_is_not_json_is_retried_then_named():
    with FakeOpenAI(faults=["body_not_json"]) as server:
        r = reasoner(server)
        assert r.reason(CTX).summary == GOOD_REPLY["summary"] and r.retries == 1
    with FakeOpenAI(faults=["body_not_json"] * 10) as server:
        with pytest.raises(ReasonerError, match="gave up after 2 attempts: the endpoint sent a body that is not"):
            reasoner(server, max_retries=1).reason(CTX)


def test_an_endpoint_that_refuses_is_one_clear_error_without_retries():
    with FakeOpenAI(faults=["401"] * 10) as server:
        with pytest.raises(ReasonerError, match="refused the request with HTTP 401.*check the key"):
            reasoner(server).reason(CTX)
        assert len(server.requests) == 1


@pytest.mark.parametrize("edit", [lambda r: r.pop("summary"), lambda r: r.update(summary=7),
                                  lambda r: r.update(summary="x" * 5000)])
def test_cached_replies_are_validated_like_fresh_ones(tmp_path, edit):
    with FakeOpenAI() as server:
        reasoner(server, tmp_path).reason(CTX)
        path = tmp_path / "cache.jsonl"
        entry = json.loads(path.read_text())
        edit(entry["reply"])  # a hand-edited cache line
        path.write_text(json.dumps(entry) + "\n")
        again = reasoner(server, tmp_path)
        assert again.reason(CTX).summary == GOOD_REPLY["summary"]  # asked again, not "error: 'summary'"
        assert again.cache_hits == 0 and again.calls == 1
    assert ResponseCache(path).get(entry["key"]) == GOOD_REPLY  # the bad entry was replaced
