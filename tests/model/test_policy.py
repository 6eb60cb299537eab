"""End-to-end shapes and losses of the tiny policy, for every policy type (pi0's action
expert reads the prefix's keys and values instead of query states)."""
import numpy as np
import pytest
import torch

from intentionvla.model import IGNORE_INDEX, build_tiny_policy
from intentionvla.model.backbone import ExpertPrefix

from tiny_fixtures import TEXTS

B = 2


def _batch(policy, image):
    return policy.build_action_batch([image, image[::-1].copy()], ["give me the phone", "hand me the marker"],
                                     ["move left to phone", "move forward right to marker"])


def _condition(policy, batch):
    return policy.action_states(batch)[0]


def test_shapes_end_to_end(policy, image):
    cfg = policy.config
    batch = _batch(policy, image)
    feats = _condition(policy, batch)
    if policy.uses_prefix:  # pi0: each VLM layer's keys and values of [image; instruction]
        assert "query_mask" not in batch and isinstance(feats, ExpertPrefix) and len(feats) == B
        assert feats.num_layers == len(policy.backbone.language_model.layers) and policy.queries is None
        assert feats.mask.sum(1).tolist() == batch["attention_mask"].sum(1).tolist()
        assert not feats.kv.requires_grad and torch.isfinite(feats.kv).all()
    else:
        assert batch["query_mask"].sum(1).tolist() == [cfg.num_queries] * B
        assert feats.shape == (B, cfg.num_queries, policy.backbone.hidden_size) and feats.dtype == torch.float32
        assert not feats.requires_grad and torch.isfinite(feats).all()
    actions = torch.rand(B, cfg.chunk_size, cfg.action_dim) * 2 - 1
    loss = policy.action_loss(feats, actions, n_noise_samples=3)
    assert loss.ndim == 0 and torch.isfinite(loss)
    sampled = policy.sample_actions(feats, steps=4, generator=torch.Generator().manual_seed(0))
    assert sampled.shape == (B, cfg.chunk_size, cfg.action_dim)
    assert sampled.abs().max() <= 1.0 + 1e-6  # clipped to min_max's range on normalized actions


def test_query_slots_follow_reasoning_or_instruction(policy, image):
    with_text = policy.build_action_batch([image], ["give me the phone"], ["move left to phone"])
    without = policy.build_action_batch([image], ["give me the phone"], None)
    if not policy.config.uses_reasoning:  # queries (pi0: the end) right after the instruction
        assert torch.equal(with_text["input_ids"], without["input_ids"])
    else:
        assert with_text["input_ids"].shape[1] > without["input_ids"].shape[1]
    if policy.uses_prefix:
        assert "query_mask" not in with_text and int(with_text["prompt_end"][0]) == with_text["input_ids"].shape[1] - 1
        return
    last_real = int(with_text["attention_mask"].sum()) - 1
    assert with_text["query_mask"][0, last_real - policy.config.num_queries + 1: last_real + 1].all()


def test_padding_does_not_change_query_features(policy, image):
    """A sample's condition is the same alone and in a right-padded batch."""
    batch = _batch(policy, image)
    alone = policy.build_action_batch([image], ["give me the phone"], ["move left to phone"])
    padded, single = _condition(policy, batch), _condition(policy, alone)
    if policy.uses_prefix:
        length = single.kv.shape[-2]
        assert torch.allclose(padded.kv[0, ..., :length, :], single.kv[0], atol=1e-5)
        assert torch.equal(padded.start[0], single.start[0])
    else:
        assert torch.allclose(padded[0], single[0], atol=1e-5)


def test_lm_batch_masks_the_prompt(policy, image):
    batch = policy.build_lm_batch([image], ["what should the robot do?"], ["move left to phone"])
    labels = batch["labels"][0]
    target = policy.tokenizer("move left to phone", add_special_tokens=False)["input_ids"]
    kept = labels[labels != IGNORE_INDEX].tolist()
    assert kept == target + [policy.tokenizer.eos_token_id]
    loss = policy.lm_loss(batch)
    assert torch.isfinite(loss) and loss > 0


def test_an_open_ended_target_trains_its_words_and_not_the_end(policy, image):
    """A counterfactual pair ("rag to hand:") is the first words of a compact reasoning: its
    labels are its tokens only, while a whole target's end is trained."""
    batch = policy.build_lm_batch([image, image], ["x", "x"], ["rag to hand:", "rag to hand:"], [True, False])
    words = policy.tokenizer("rag to hand:", add_special_tokens=False)["input_ids"]
    kept = [row[row != IGNORE_INDEX].tolist() for row in batch["labels"]]
    assert kept == [words, words + [policy.tokenizer.eos_token_id]]


def test_query_features_with_grad_reaches_queries(image):
    policy = build_tiny_policy("intentionvla", TEXTS, vocab_size=512)
    policy.backbone.requires_grad_(False)  # stage 2's frozen VLM
    batch = policy.build_action_batch([image], ["give me the phone"], ["move left to phone"])
    feats = policy.query_features(batch, grad=True)
    actions = torch.zeros(1, policy.config.chunk_size, policy.config.action_dim)
    policy.action_loss(feats, actions).backward()
    assert policy.queries.grad is not None and policy.queries.grad.abs().sum() > 0
    assert all(p.grad is None for p in policy.backbone.parameters())


def test_action_loss_decreases_on_one_batch(image):
    torch.manual_seed(0)
    policy = build_tiny_policy("intentionvla", TEXTS, vocab_size=512, seed=1, diffusion_hidden=128)
    feats = policy.query_features(_batch(policy, image))  # cached, detached features
    actions = torch.rand(B, policy.config.chunk_size, policy.config.action_dim) * 2 - 1
    opt = torch.optim.AdamW(policy.action_expert.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(30):
        loss = policy.action_loss(feats, actions, n_noise_samples=4, generator=gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.6 * np.mean(losses[:5])


def test_state_token_is_required_when_configured(image):
    policy = build_tiny_policy("intentionvla", TEXTS, vocab_size=512, use_state=True)
    feats = policy.query_features(policy.build_action_batch([image], ["go"], ["move left to phone"]))
    actions = torch.zeros(1, policy.config.chunk_size, 7)
    with pytest.raises(ValueError, match="use_state"):
        policy.action_loss(feats, actions)
    assert torch.isfinite(policy.action_loss(feats, actions, state=torch.zeros(1, 7)))
    assert policy.sample_actions(feats, steps=2, state=torch.zeros(1, 7)).shape == (1, 16, 7)


def test_bad_inputs_raise(policy, image):
    feats = _condition(policy, policy.build_action_batch([image], ["go"], ["x"]))
    with pytest.raises(ValueError, match="actions must have shape"):
        policy.action_loss(feats, torch.zeros(1, 8, 7))
    with pytest.raises(ValueError, match="uint8"):
        policy.build_action_batch([image.astype(np.float32)], ["go"], ["x"])
    with pytest.raises(ValueError, match="same length"):
        policy.build_lm_batch([image], ["a", "b"], ["c"])


def test_object_poses_tokens_are_required_exactly_when_the_head_exists(image):
    """object_poses: the DiT reads pose tokens beside the connector's; a policy built with the
    head refuses to act without them, one built without refuses them, and a bad state width
    is named."""
    plain = build_tiny_policy("intentionvla", TEXTS)
    with pytest.raises(ValueError, match="pose.objects"):
        build_tiny_policy("intentionvla", TEXTS, pose={})  # which objects it can be told to locate
    posed = build_tiny_policy("intentionvla", TEXTS, pose={"objects": ["phone", "hand", "charger"]})
    feats, prompt = posed.action_states(_batch(posed, image))  # (B, N, D), (B, D)
    actions = torch.zeros(B, posed.config.chunk_size, posed.config.action_dim)
    state = np.zeros((B, 7), np.float32)
    with pytest.raises(ValueError, match="pass prompt_states"):  # the default selector reads the prompt
        posed.pose_tokens(np.stack([image, image[::-1].copy()]), state)
    tokens = posed.pose_tokens(np.stack([image, image[::-1].copy()]), state, prompt)
    assert tokens.shape == (B, posed.config.num_queries, posed.config.diffusion_hidden)
    assert torch.isfinite(posed.action_loss(feats, actions, pose_tokens=tokens))
    with pytest.raises(ValueError, match="built with a pose head: pass pose_tokens"):
        posed.sample_actions(feats)
    with pytest.raises(ValueError, match="without a pose head"):
        plain.action_loss(plain.query_features(_batch(plain, image)), actions, pose_tokens=tokens)
    with pytest.raises(ValueError, match="end-effector state"):
        posed.pose_tokens(image[None], np.zeros((1, 6), np.float32), prompt[:1])
    # which objects: a one-hot choice from the prompt's state, trained by the named objects' cross-entropy
    head = posed.object_poses
    states = posed.selector_states(prompt)  # (B, 1, D)
    objects = head.object_index([("phone", "hand"), ("phone", "charger")])
    assert objects.tolist() == [[0, 1], [0, 2]]  # indices into pose.objects
    with pytest.raises(ValueError, match=r"\['cup'\] are not among"):
        head.object_index([("cup", "hand")])
    maps = head.maps(np.stack([image, image]))
    env = torch.zeros(B, 10)
    pixels = torch.zeros(B, 2, 2)
    opt = torch.optim.Adam(head.classifier.parameters(), 0.05)
    for _ in range(30):
        loss = head.loss(maps, states, torch.from_numpy(state), env, pixels, objects)
        opt.zero_grad(), loss.backward(), opt.step()
    named = [tuple(head.objects[i] for i in pair) for pair in head.object_logits(states).argmax(-1).tolist()]
    assert named == [("phone", "hand"), ("phone", "charger")]
    told = head.localizer.predict(maps, torch.from_numpy(state), head.selector(objects))
    assert torch.allclose(head.estimate(maps, states, torch.from_numpy(state)), told)
    # the trunk is ImageNet's and stays frozen in training mode
    posed.train()
    assert not posed.object_poses.trunk.training
    assert not any(p.requires_grad for p in posed.object_poses.trunk.parameters())


def test_the_prompt_state_does_not_read_the_reasoning(image):
    """The object classifier reads the prompt's state, so another reasoning (the VLM's own at
    inference, the annotation's in training) leaves it unchanged; the query states follow it."""
    posed = build_tiny_policy("intentionvla", TEXTS, pose={"objects": ["phone", "hand", "marker"]})
    a = posed.action_states(posed.build_action_batch([image], ["give me the phone"], ["move left to phone"]))
    b = posed.action_states(posed.build_action_batch([image], ["give me the phone"], ["move down to marker"]))
    torch.testing.assert_close(posed.selector_states(a[1]), posed.selector_states(b[1]), atol=1e-5, rtol=0)
    assert not torch.allclose(a[0], b[0], atol=1e-3)  # the query states do follow it


def test_the_prompt_state_pools_the_prompt_text_only(image):
    """The prompt's state: the mean of the final states over the prompt's text tokens. It
    ignores the reasoning, differs from the last token's state, and leaves out the image
    placeholders (an equal mean computed by hand)."""
    posed = build_tiny_policy("intentionvla", TEXTS, pose={"objects": ["phone", "hand", "marker"]})
    batch = posed.build_action_batch([image], ["give me the phone"], ["move left to phone"])
    queries, mean = posed.action_states(batch)
    other = posed.action_states(posed.build_action_batch([image], ["give me the phone"], ["move down to marker"]))
    torch.testing.assert_close(mean, other[1], atol=1e-5, rtol=0)
    hidden = posed._backbone_hidden(batch, with_queries=True)[0].float()  # (L, D)
    ids, end = batch["input_ids"][0], int(batch["prompt_end"][0])
    text = [i for i in range(end + 1) if ids[i] != posed.backbone.image_token_id]
    assert 0 < len(text) < end + 1  # the prompt holds image placeholders, and they are left out
    torch.testing.assert_close(mean[0], hidden[text].mean(0), atol=1e-5, rtol=0)
    assert not torch.allclose(hidden[end], mean[0], atol=1e-3)  # not the last token's state
    assert posed.selector_states(mean).shape == (1, 1, posed.backbone.hidden_size)
    # in a right-padded batch of prompts of different lengths each row pools its own prompt
    texts = ["give me the phone", "I need something to write a note to my mother with"]
    both = posed.action_states(posed.build_action_batch([image, image], texts, ["stay at phone"] * 2))[1]
    alone = [posed.action_states(posed.build_action_batch([image], [t], ["stay at phone"]))[1][0] for t in texts]
    torch.testing.assert_close(both, torch.stack(alone), atol=1e-4, rtol=0)


def test_the_pair_the_reasoning_names_drives_the_pose_condition(image):
    """pose namer "reasoning": the localizer is told the (target, destination) the reasoning
    names and nothing else; another pair moves the pose tokens, no pair (or no reasoning)
    tells it no object, and the instruction plays no part."""
    posed = build_tiny_policy("intentionvla", TEXTS, pose={"objects": ["phone", "hand", "marker"],
                                                           "namer": "reasoning"})
    feats, prompt = posed.action_states(_batch(posed, image))
    state = np.zeros((1, 7), np.float32)
    pixels = image[None]

    def tokens(reasoning: str, instruction: str = "give me the phone") -> torch.Tensor:
        return posed.pose_tokens(pixels, state, prompt[:1], [instruction], [reasoning])

    phone = tokens("phone to hand: move left to phone")
    assert torch.equal(phone, tokens("phone to hand: move up to hand", instruction="I need to write"))
    chain = "1. The user needs to call.\n2. The phone serves it.\nphone [1, 2, 3, 4].\nphone to hand: move left to phone"
    assert torch.equal(phone, tokens(chain))  # a chain (ECoT's) names the pair of its last line
    marker = tokens("marker to hand: move left to marker")
    assert not torch.allclose(phone, marker, atol=1e-4)  # the reasoning's target moves the condition
    head = posed.object_poses
    assert head.pair_selector([("marker", "hand")]).view(2, 3).tolist() == [[0, 0, 1], [0, 1, 0]]
    assert head.pair_selector([None]).abs().sum() == 0
    unnamed = tokens("move left to phone")  # no pair: the localizer is told no object
    told_nothing = posed._pose_condition_tokens(state, head.localizer.predict(
        head.maps(pixels), torch.from_numpy(state), torch.zeros(1, 6)))
    assert torch.equal(unnamed, told_nothing) and not torch.allclose(unnamed, phone, atol=1e-4)
    with pytest.raises(ValueError, match="pass one reasoning text per image"):
        posed.pose_tokens(pixels, state, prompt[:1], ["give me the phone"])
    with pytest.raises(ValueError, match="reads the pair the policy's reasoning names; a action-only policy decodes none"):
        build_tiny_policy("action-only", TEXTS, pose={"objects": ["phone", "hand"], "namer": "reasoning"})
