"""The behavior foundation model: a MaskedMimic-style masked transformer policy (SPEC section 2).

Tokens: the state (never masked), the sparse future targets (11, each with its own visibility),
text, and any extra tokens (a task token) a caller appends. A transformer encoder with no
positional embedding reads them; masked tokens are hidden from every query. The output at the state
token feeds a prior head (mu, logvar of a 64-d latent); during distillation a posterior encoder that
sees the unmasked future adds a residual to mu. A decoder MLP maps (state, z) to the action mean;
the policy's log-std is fixed at -2.9. At inference z = mu_prior.

Every size is a BFMConfig field: BFMConfig() is the CPU default, BFMConfig.paper() MaskedMimic's.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import nn

from tasktokens.checkpoints import atomic_save, load_checkpoint, recorded_actuation
from tasktokens import keys
from tasktokens.envs.priors import (
    ENTRIES,
    NUM_TARGETS,
    TARGET_FEATURES,
    TARGET_MASK,
    TARGET_SLOTS,
    TARGETS,
    TEXT,
    TEXT_FEATURES,
    TEXT_MASK,
)
from tasktokens.modules.normalizer import RunningNorm
from tasktokens.modules.tokenizers import TokenEncoder, TokenSequence, mlp, seen_tokens
from tasktokens.names import DEFAULT_ACTUATION

FORMAT_VERSION = 1
# forward's argument names -> the TensorDict keys the env writes them under
BFM_INPUTS = {"observation": keys.OBSERVATION, "targets": TARGETS, "target_slots": TARGET_SLOTS,
              "target_mask": TARGET_MASK, "text": TEXT, "text_mask": TEXT_MASK}


def bfm_inputs(td: TensorDictBase) -> dict[str, torch.Tensor]:
    """The BFM's forward arguments from an env TensorDict: `bfm(**bfm_inputs(td))`."""
    return {name: td.get(key) for name, key in BFM_INPUTS.items()}


@dataclass(frozen=True)
class BFMConfig:
    obs_size: int = 223
    action_size: int = 28
    width: int = 128
    layers: int = 3
    heads: int = 4
    ffn: int = 256
    token_hidden: tuple[int, ...] = (256,)
    latent: int = 64
    prior_hidden: tuple[int, ...] = (128,)
    posterior_hidden: tuple[int, ...] = (512, 256)
    decoder_hidden: tuple[int, ...] = (512, 256)
    log_std: float = -2.9
    num_targets: int = NUM_TARGETS
    target_features: int = TARGET_FEATURES + 2 * ENTRIES  # features plus the slot visibility bits
    text_features: int = TEXT_FEATURES
    future_size: int = NUM_TARGETS * (TARGET_FEATURES + 2 * ENTRIES)  # the posterior's unmasked future

    @staticmethod
    def paper() -> "BFMConfig":
        """MaskedMimic's sizes: d 512, 4 layers, 4 heads, FFN 1024 (a GPU config)."""
        return BFMConfig(width=512, layers=4, heads=4, ffn=1024, token_hidden=(256, 256), prior_hidden=(256, 128),
                         posterior_hidden=(1024, 1024, 1024), decoder_hidden=(1024, 1024, 1024))

    @staticmethod
    def tiny() -> "BFMConfig":
        """A BFM small enough for tests and smoke runs (d 16, 1 layer): the same graph, seconds to build."""
        return BFMConfig(width=16, layers=1, heads=2, ffn=32, token_hidden=(16,), prior_hidden=(16,),
                         posterior_hidden=(32,), decoder_hidden=(32,))

    @staticmethod
    def from_dict(d: dict) -> "BFMConfig":
        known = {f.name for f in fields(BFMConfig)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"BFM config has unknown fields {sorted(unknown)}")
        return BFMConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def _attend(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
    """softmax(q k^T / sqrt(d)) v over the visible keys, (N, heads, T', d) queries on (N, heads, T, d)
    keys and values. Written out rather than F.scaled_dot_product_attention, whose CPU kernel is
    tuned for long sequences: on the BFM's 4-14 tokens this is about half its time forward and
    backward, and a single query (the last layer's) goes faster still as a broadcast product."""
    scale = q.shape[-1] ** -0.5
    if q.shape[-2] == 1:
        scores = (q * k).sum(-1).unsqueeze(-2) * scale
    else:
        scores = (q @ k.transpose(-1, -2)) * scale
    weights = scores.masked_fill(~visible[:, None, None, :], float("-inf")).softmax(-1)
    if q.shape[-2] == 1:
        return (weights.transpose(-1, -2) * v).sum(-2, keepdim=True)
    return weights @ v


def _self_attention(attn: nn.MultiheadAttention, x: torch.Tensor, visible: torch.Tensor,
                    queries: int | None) -> torch.Tensor:
    """attn(x[:, :queries], x, x) with the keys where `visible` (N, T) is False ignored, as
    nn.MultiheadAttention computes it, on batch-first (N, T, d) tensors throughout. Its own path
    transposes to (T, N, d), runs the packed projection as a batched matmul and copies q, k, v out
    of it, and its backward zero-fills each of them whole."""
    if attn.dropout and attn.training:
        raise NotImplementedError("the BFM's attention has no dropout (BFMConfig builds it with 0)")
    n, t, d = x.shape
    heads = attn.num_heads
    w, b = attn.in_proj_weight, attn.in_proj_bias
    if queries is None:
        q, k, v = F.linear(x, w, b).chunk(3, dim=-1)
    else:
        q = F.linear(x[:, :queries], w[:d], b[:d])
        k, v = F.linear(x, w[d:], b[d:]).chunk(2, dim=-1)

    def split(y: torch.Tensor) -> torch.Tensor:  # (N, T', d) -> (N, heads, T', d / heads)
        return y.view(n, y.shape[1], heads, d // heads).transpose(1, 2)

    out = _attend(split(q), split(k), split(v), visible)
    return attn.out_proj(out.transpose(1, 2).reshape(n, q.shape[1], d))


def _encoder_layer(layer: nn.TransformerEncoderLayer, x: torch.Tensor, visible: torch.Tensor,
                   queries: int | None = None) -> torch.Tensor:
    """layer(x, src_key_padding_mask=~visible), for the first `queries` tokens only when given (every
    token still serves as key and value): the last layer needs the state token's output alone."""
    if layer.norm_first:
        raise NotImplementedError("the BFM's layers are post-norm (nn.TransformerEncoderLayer's default)")
    h = x if queries is None else x[:, :queries]
    h = layer.norm1(h + layer.dropout1(_self_attention(layer.self_attn, x, visible, queries)))
    return layer.norm2(h + layer.dropout2(layer.linear2(layer.dropout(layer.activation(layer.linear1(h))))))


def torch_encoder_layer(layer: nn.TransformerEncoderLayer, x: torch.Tensor, visible: torch.Tensor,
                        queries: int | None = None) -> torch.Tensor:
    """What `_encoder_layer` computes, by nn.TransformerEncoderLayer's own forward: the path it
    replaces, kept as the reference that tests and benchmarks/update_profile.py compare it with."""
    out = layer(x, src_key_padding_mask=~visible)
    return out if queries is None else out[:, :queries]


class BehaviorFoundationModel(nn.Module):
    """(state, prior tokens, extra tokens) -> action mean, through a masked transformer."""

    def __init__(self, config: BFMConfig = BFMConfig()) -> None:
        super().__init__()
        c = self.config = config
        self.state_tokens = TokenEncoder(c.obs_size, c.width, c.token_hidden)
        self.target_tokens = TokenEncoder(c.target_features, c.width, c.token_hidden)
        self.text_tokens = TokenEncoder(c.text_features, c.width, c.token_hidden)
        self.sequence = TokenSequence()
        layer = nn.TransformerEncoderLayer(c.width, c.heads, c.ffn, dropout=0.0, batch_first=True)
        self.transformer = nn.TransformerEncoder(layer, c.layers, enable_nested_tensor=False)
        self.prior_mu = mlp([c.width, *c.prior_hidden, c.latent])
        self.prior_logvar = mlp([c.width, *c.prior_hidden, c.latent])
        self.posterior = mlp([c.obs_size + c.future_size, *c.posterior_hidden, 2 * c.latent])
        self.posterior_norm = RunningNorm(c.obs_size + c.future_size)
        self.decoder_norm = RunningNorm(c.obs_size)
        self.decoder = mlp([c.obs_size + c.latent, *c.decoder_hidden, c.action_size])
        self.register_buffer("log_std", torch.full((c.action_size,), c.log_std))
        self.actuation = DEFAULT_ACTUATION  # the humanoid's gains it acts through; load_bfm sets its checkpoint's
        self._frozen = False

    # ------------------------------------------------------------ tokens
    def tokens(self, observation: torch.Tensor, targets: torch.Tensor, target_slots: torch.Tensor,
               target_mask: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor,
               extra: list[tuple[torch.Tensor, torch.Tensor]] = ()) -> tuple[torch.Tensor, torch.Tensor]:
        """The token sequence (N, T, d) and its visibility (N, T): state, targets, text, extras."""
        n = observation.shape[0]
        state = self.state_tokens(observation).unsqueeze(1)
        target_in = torch.cat((targets, target_slots.to(targets.dtype)), dim=-1)
        groups = [
            (state, torch.ones(n, 1, dtype=torch.bool, device=observation.device)),
            self._encode(self.target_tokens, target_in, target_mask),
            self._encode(self.text_tokens, text.unsqueeze(1), text_mask),
            *extra,
        ]
        return self.sequence(groups)

    def _encode(self, encoder: TokenEncoder, x: torch.Tensor, visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One token group (N, k, d) and its visibility. Outside training only the tokens that some
        row sees are encoded (the sequence leaves the others out anyway; with Direction's J.C. that
        skips 9 of 11 targets and the text, about a quarter of the forward); in training every token
        is, so that the normalisers learn from every row as they did in pretraining."""
        if not self.training:
            x, visible = seen_tokens(x, visible)
        return encoder(x), visible

    def prior(self, tokens: torch.Tensor, visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, logvar) of the latent, read at the state token (index 0)."""
        x = tokens
        *layers, last = self.transformer.layers
        for layer in layers:
            x = _encoder_layer(layer, x, visible)
        feature = _encoder_layer(last, x, visible, queries=1)[:, 0]
        return self.prior_mu(feature), self.prior_logvar(feature)

    def decode(self, observation: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(torch.cat((self.decoder_norm(observation), z), dim=-1))

    def posterior_residual(self, observation: torch.Tensor, future: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu_e, logvar_e) from the state and the unmasked future (distillation only)."""
        out = self.posterior(self.posterior_norm(torch.cat((observation, future), dim=-1)))
        return out.chunk(2, dim=-1)

    def forward(self, observation: torch.Tensor, targets: torch.Tensor, target_slots: torch.Tensor,
                target_mask: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor,
                extra_tokens: torch.Tensor | None = None, extra_mask: torch.Tensor | None = None) -> torch.Tensor:
        """Action mean with z = mu_prior; extra_tokens (N, k, d) join the sequence (a task token),
        visible where extra_mask (N, k) is True (all of them by default)."""
        extra = []
        if extra_tokens is not None:
            if extra_mask is None:
                extra_mask = torch.ones(extra_tokens.shape[:2], dtype=torch.bool, device=extra_tokens.device)
            extra = [(extra_tokens, extra_mask)]
        mu, _ = self.prior(*self.tokens(observation, targets, target_slots, target_mask, text, text_mask, extra))
        return self.decode(observation, mu)

    # ------------------------------------------------------------ freezing
    def freeze(self) -> "BehaviorFoundationModel":
        """Parameters fixed, normalisers fixed, eval mode kept even under .train(); gradients
        still flow through the model to its inputs (no no_grad anywhere)."""
        for p in self.parameters():
            p.requires_grad_(False)
        for m in self.modules():
            if isinstance(m, RunningNorm):
                m.frozen = True
        self._frozen = True
        return self.eval()

    @property
    def frozen(self) -> bool:
        return self._frozen

    def train(self, mode: bool = True) -> "BehaviorFoundationModel":
        return super().train(mode and not self._frozen)


# ---------------------------------------------------------------- checkpoints
def content_hash(model: BehaviorFoundationModel) -> str:
    """sha256 of the config and every tensor of the state_dict: names a BFM exactly."""
    digest = hashlib.sha256(json.dumps(asdict(model.config), sort_keys=True).encode())
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def save_bfm(model: BehaviorFoundationModel, path: str | Path, metrics: dict | None = None) -> str:
    """Write config, weights (normaliser statistics included), metrics, the content hash and
    `model.actuation`, the humanoid's gains and action scale it was distilled on and acts through."""
    record = {
        "format_version": FORMAT_VERSION,
        "config": asdict(model.config),
        "state_dict": model.state_dict(),
        "metrics": metrics or {},
        "hash": content_hash(model),
        "actuation": model.actuation,
    }
    atomic_save(record, path)
    return record["hash"]


def default_bfm_path() -> Path:
    from importlib import resources

    return Path(str(resources.files("tasktokens") / "data" / "bfm" / "bfm.pt"))


def _bfm_file(path: str | Path | None) -> Path:
    """The BFM checkpoint's path (default: the shipped one), refused by name when it is missing."""
    path = Path(path) if path is not None else default_bfm_path()
    if not path.exists():
        raise FileNotFoundError(f"no BFM checkpoint at {path}" + (
            " (the reference BFM is not shipped yet: pretrain one with tasktokens pretrain-expert, then "
            "tasktokens pretrain-distill, and pass its student.pt)" if path == default_bfm_path() else ""))
    return path


def bfm_actuation(path: str | Path | None = None) -> str:
    """The actuation a BFM checkpoint (default: the shipped one) acts through, without building it:
    the envs of a run on it are made before the BFM is loaded."""
    return recorded_actuation(load_checkpoint(_bfm_file(path)))


def load_bfm(path: str | Path | None = None, frozen: bool = True) -> BehaviorFoundationModel:
    """Load a BFM checkpoint (default: the shipped one), checked, and frozen unless asked not to.

    Refuses, naming the problem, a missing file, a file that is not a BFM checkpoint, another format
    version, a config this code cannot build, weights that do not fit the config, and contents whose
    hash does not match the one recorded (a corrupted or edited file).
    """
    path = _bfm_file(path)
    record = load_checkpoint(path)
    if "format_version" not in record:
        raise ValueError(f"{path} is not a BFM checkpoint (no format_version)")
    if record["format_version"] != FORMAT_VERSION:
        raise ValueError(f"{path} has BFM format version {record['format_version']}; this code reads {FORMAT_VERSION}")
    config = BFMConfig.from_dict(record["config"])
    model = BehaviorFoundationModel(config)
    try:
        model.load_state_dict(record["state_dict"], strict=True)
    except RuntimeError as e:
        raise ValueError(f"{path}: weights do not match its config: {e}") from e
    if content_hash(model) != record.get("hash"):
        raise ValueError(f"{path}: content hash mismatch: the file is corrupted or was edited")
    model.metrics = record.get("metrics", {})
    model.actuation = recorded_actuation(record)  # a BFM saved before the choice: the default
    return model.freeze() if frozen else model


__all__ = ["BFM_INPUTS", "BFMConfig", "BehaviorFoundationModel", "bfm_actuation", "bfm_inputs", "content_hash",
           "load_bfm", "save_bfm"]
