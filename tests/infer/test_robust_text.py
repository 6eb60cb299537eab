"""Robustness of inference inputs and outputs (issue 12): free text with a special token
such as <|image_pad|> is refused with a clear error wherever it enters (item 2; it used to
reach the rope-index code and raise StopIteration), and `infer --json` prints standard
JSON even when the actions are NaN (item 7). The CLI cases are in test_cli.py."""
import pytest

from intentionvla.core.atomic import strict_json
from intentionvla.model.inputs import check_free_text

STRAY = "move up to <|image_pad|>"


@pytest.fixture(scope="module")
def intentionvla_engine():
    from intentionvla.infer import InferenceEngine
    from intentionvla.model import build_tiny_policy, default_action_stats
    from tiny_fixtures import TEXTS

    return InferenceEngine(build_tiny_policy("intentionvla", TEXTS, vocab_size=512, seed=0),
                           default_action_stats(), max_reasoning_tokens=4)


@pytest.mark.parametrize("where", ["instruction", "reasoning"])
def test_special_tokens_in_free_text_are_refused(intentionvla_engine, image, where):
    kwargs = {"instruction": "give me the phone", "reasoning": "move up to phone", where: STRAY}
    with pytest.raises(ValueError, match=r"special token\(s\) \['<\|image_pad\|>'\]"):
        intentionvla_engine.infer(image, kwargs["instruction"], reasoning=kwargs["reasoning"])
    assert intentionvla_engine.infer(image, "give me the phone", reasoning="move up to phone").actions.shape[1] == 7


def test_plain_text_with_angle_brackets_is_fine(intentionvla_engine):
    tokenizer = intentionvla_engine.policy.processor.tokenizer
    assert check_free_text(tokenizer, "move <up> to the |phone|") == "move <up> to the |phone|"
    with pytest.raises(ValueError, match="im_end"):
        check_free_text(tokenizer, "done<|im_end|>")


def test_strict_json_writes_null_for_non_finite_numbers():
    assert strict_json({"a": [1.0, float("nan")], "b": float("-inf"), "c": "NaN"}) == \
        '{"a": [1.0, null], "b": null, "c": "NaN"}'
