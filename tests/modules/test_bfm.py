import pytest
import torch

from tasktokens.envs.priors import ENTRIES, NUM_TARGETS, TARGET_FEATURES, TEXT_FEATURES
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel, content_hash, load_bfm, save_bfm
from tasktokens.modules.normalizer import RunningNorm

TINY = BFMConfig(width=32, layers=2, heads=2, ffn=64, token_hidden=(32,), prior_hidden=(32,),
                 posterior_hidden=(64,), decoder_hidden=(64,))


def _inputs(n=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    return dict(
        observation=torch.randn(n, 223, generator=g),
        targets=torch.randn(n, NUM_TARGETS, TARGET_FEATURES, generator=g),
        target_slots=torch.rand(n, NUM_TARGETS, 2 * ENTRIES, generator=g) < 0.5,
        target_mask=torch.tensor([[True, False] * 5 + [True]] * n),
        text=torch.randn(n, TEXT_FEATURES, generator=g),
        text_mask=torch.zeros(n, 1, dtype=torch.bool),
    )


def _model(seed=0):
    torch.manual_seed(seed)
    return BehaviorFoundationModel(TINY).eval()


def test_masked_tokens_do_not_change_the_output_and_visible_ones_do():
    model = _model()
    x = _inputs()
    base = model(**x)
    hidden = dict(x, targets=x["targets"].clone())
    hidden["targets"][:, 1] += 10.0  # token 1 is masked
    hidden["text"] = x["text"] + 10.0  # text is masked
    torch.testing.assert_close(model(**hidden), base)
    shown = dict(x, targets=x["targets"].clone())
    shown["targets"][:, 0] += 10.0  # token 0 is visible
    assert not torch.allclose(model(**shown), base)


def test_a_token_hidden_in_some_rows_changes_only_the_rows_that_see_it():
    model = _model()
    x = _inputs()
    x["target_mask"] = x["target_mask"].clone()
    x["target_mask"][0, 1] = True  # token 1: visible in row 0 only, so the sequence keeps it
    base = model(**x)
    moved = dict(x, targets=x["targets"].clone())
    moved["targets"][:, 1] += 10.0
    out = model(**moved)
    torch.testing.assert_close(out[1:], base[1:])
    assert not torch.allclose(out[0], base[0])


def test_tokens_hidden_in_every_row_are_left_out_without_changing_the_output():
    model = _model()
    x = _inputs()
    tokens, visible = model.tokens(**x)
    assert tokens.shape[1] == visible.shape[1] == 1 + 6  # state + the 6 visible targets; no text
    seeing = dict(x, target_mask=x["target_mask"].clone(), text_mask=x["text_mask"].clone())
    seeing["target_mask"][0], seeing["text_mask"][0] = True, True  # row 0 sees every token
    assert model.tokens(**seeing)[0].shape[1] == 1 + NUM_TARGETS + 1
    torch.testing.assert_close(model(**seeing)[1:], model(**x)[1:])


def test_outside_training_only_the_tokens_some_row_sees_are_encoded_with_the_same_action_and_gradient():
    model = _model()
    x = _inputs()
    widths = []
    for encoder in (model.target_tokens, model.text_tokens):
        encoder.register_forward_hook(lambda module, args, out: widths.append(args[0].shape[1]))

    def action_and_token_gradient():
        token = torch.ones(4, 1, TINY.width, requires_grad=True)
        action = model(**x, extra_tokens=token)
        action.pow(2).sum().backward()
        return action.detach(), token.grad

    skipping = action_and_token_gradient()
    assert widths == [6, 0]  # the 6 visible targets; no text
    for m in model.modules():
        if isinstance(m, RunningNorm):
            m.frozen = True  # training mode, statistics fixed: the same function, every token encoded
    widths.clear()
    model.train()
    for every, skipped in zip(action_and_token_gradient(), skipping):
        torch.testing.assert_close(every, skipped)
    assert widths == [NUM_TARGETS, 1]


@pytest.mark.parametrize("training", [False, True])
def test_the_batch_first_layers_match_torchs_transformer_in_value_and_gradient(training):
    from tasktokens.modules.bfm import _encoder_layer

    model = _model().train(training)
    inputs = _inputs(n=6)
    inputs["target_mask"] = torch.rand(6, NUM_TARGETS, generator=torch.Generator().manual_seed(1)) < 0.5
    tokens, visible = model.tokens(**inputs)  # each row sees its own targets
    tokens = tokens.detach().requires_grad_(True)
    ours, theirs = tokens, tokens
    *layers, last = model.transformer.layers
    for layer in layers:
        ours, theirs = _encoder_layer(layer, ours, visible), layer(theirs, src_key_padding_mask=~visible)
        torch.testing.assert_close(ours[visible], theirs[visible])  # a hidden token's own output is never read
    state = _encoder_layer(last, ours, visible, queries=1)[:, 0]
    torch.testing.assert_close(state, last(theirs, src_key_padding_mask=~visible)[:, 0])
    full = model.transformer(tokens, src_key_padding_mask=~visible)[:, 0]
    torch.testing.assert_close(model.prior(tokens, visible)[0], model.prior_mu(full))
    (grad_ours,) = torch.autograd.grad(state.square().sum(), tokens)
    (grad_theirs,) = torch.autograd.grad(full.square().sum(), tokens)
    torch.testing.assert_close(grad_ours, grad_theirs)
    assert (~visible).any() and (grad_ours[~visible] == 0).all()  # hidden tokens reach nothing


def test_frozen_bfm_gets_no_gradient_and_no_update_while_an_extra_token_does():
    model = _model().freeze()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    token = torch.zeros(4, 1, TINY.width, requires_grad=True)
    optimizer = torch.optim.Adam([token, *[p for p in model.parameters()]], lr=0.1)
    model.train()  # a frozen BFM stays in eval mode
    assert not model.training
    loss = model(**_inputs(), extra_tokens=token).pow(2).sum()
    loss.backward()
    optimizer.step()
    assert token.grad is not None and token.grad.abs().sum() > 0
    assert all(p.grad is None for p in model.parameters())
    for k, v in model.state_dict().items():
        assert torch.equal(v, before[k]), k  # weights and normaliser statistics unchanged


def test_normalisers_learn_in_training_unless_frozen():
    model = _model().train()
    model(**_inputs())
    assert model.state_tokens.norm.count > 0


def test_checkpoint_round_trip_is_bit_exact(tmp_path):
    model = _model().train()
    model(**_inputs())  # non-trivial normaliser statistics
    model.eval()
    path = tmp_path / "bfm.pt"
    digest = save_bfm(model, path, metrics={"success": 0.5})
    loaded = load_bfm(path)
    assert loaded.frozen and loaded.metrics == {"success": 0.5} and content_hash(loaded) == digest
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    x = _inputs(seed=3)
    assert torch.equal(model.freeze()(**x), loaded(**x))  # same kernels: frozen, like the loaded one


def test_corrupted_and_incompatible_files_are_refused(tmp_path):
    path = tmp_path / "bfm.pt"
    save_bfm(_model(), path)
    broken = tmp_path / "broken.pt"
    data = bytearray(path.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)
    broken.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupted|hash"):
        load_bfm(broken)
    record = torch.load(path, weights_only=True)
    record["config"]["width"] = 64  # weights no longer fit
    wrong = tmp_path / "wrong.pt"
    torch.save(record, wrong)
    with pytest.raises(ValueError, match="do not match its config"):
        load_bfm(wrong)
    record["config"]["colour"] = "blue"
    torch.save(record, wrong)
    with pytest.raises(ValueError, match="unknown fields"):
        load_bfm(wrong)
    record = torch.load(path, weights_only=True)
    record["format_version"] = 99
    torch.save(record, wrong)
    with pytest.raises(ValueError, match="format version 99"):
        load_bfm(wrong)
    with pytest.raises(FileNotFoundError):
        load_bfm(tmp_path / "missing.pt")


def test_paper_config_size():
    model = BehaviorFoundationModel(BFMConfig.paper())
    transformer = sum(p.numel() for p in model.transformer.parameters())
    assert transformer == 4 * 2_102_784  # MaskedMimic's 4 layers at d 512, FFN 1024
