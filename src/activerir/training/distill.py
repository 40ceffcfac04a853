"""``activerir distill-renderer``: a cheaper FS-RIR that imitates a trained one (beyond the paper).

The student (preset ``cpu-lite`` by default: a basis decoder, pooled encoder inputs; see
:class:`~activerir.models.fsrir.FSRIRConfig`) takes every tensor it shares with the teacher
(pose encodings, token projections, both transformers, the query and locality layers, the
encoders' weights), then learns what it does not share, part by part, each against the
teacher's own intermediate values on training contexts:

1. the decoder: the teacher's decoder input tokens and output log magnitudes are collected
   from ``decoder_batches`` training batches; the basis starts as their principal components
   and the MLP is fitted to the components' coefficients (squared error in log magnitude);
2. the encoders: the student's echo and visual encoders, reading pooled inputs, are fitted to
   the teacher's per-sample features (squared error).

The result (``OUT/distilled.pt``, with the teacher's digest and each part's loss in its extra)
is then fine-tuned end to end with ``activerir train-renderer --preset cpu-lite --init-from
OUT/distilled.pt``. ``OUT/distill.json`` holds the validation STFT L1 of teacher and student.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tqdm import tqdm

from activerir.data.build import load_split
from activerir.io import file_digest, write_json_atomic
from activerir.models.checkpoint import load_checkpoint, save_checkpoint
from activerir.models.fsrir import FSRIR, BasisDecoder, FSRIRConfig
from activerir.training.renderer import validate
from activerir.training.sampler import ContextSampler


@dataclass(frozen=True)
class DistillRendererArgs:
    """activerir distill-renderer"""

    teacher: str = "cpu"  # FS-RIR checkpoint to imitate (cpu: the committed fsrir-cpu.pt)
    preset: str = "cpu-lite"  # the student's FS-RIR preset
    data_profile: str = "cpu"  # dataset profile
    root: str = "data"  # dataset root
    out: str = "runs/fsrir-lite"  # writes OUT/distilled.pt and OUT/distill.json
    num_train_scenes: int | None = None  # use only the first N training scenes
    num_val_scenes: int | None = None  # use only the first N validation scenes
    decoder_batches: int = 40  # teacher batches whose (token, output) pairs fit the decoder
    decoder_steps: int = 4000  # decoder MLP steps (minibatches of 512 pairs)
    encoder_steps: int = 1000  # encoder steps (one training batch's context samples each)
    batch: int = 8  # datapoints per training batch
    max_context: int = 40  # largest context drawn
    lr: float = 1e-3  # Adam learning rate of both parts
    seed: int = 0  # sampler and initialisation seed
    threads: int = 0  # torch threads (0: torch's default)
    progress: bool = True  # show progress bars


def shared_weights(student: FSRIR, teacher: FSRIR) -> list[str]:
    """Copy every tensor of equal name and shape from teacher to student; the names the
    student has and the teacher cannot give (ValueError if any lies outside the parts a
    distillation learns: the spectrogram decoder)."""
    mine, theirs = student.state_dict(), teacher.state_dict()
    own = sorted(k for k in mine if k not in theirs or theirs[k].shape != mine[k].shape)
    outside = [k for k in own if not k.startswith("spec_decoder.")]
    if outside:
        raise ValueError(f"the teacher (preset {teacher.config.preset!r}) cannot give the "
                         f"student (preset {student.config.preset!r}) {outside}: distil from a "
                         "renderer of the same transformer and encoder architecture")
    with torch.no_grad():
        for k, t in mine.items():
            if k not in own:
                t.copy_(theirs[k])
    return own


def collect_decoder_pairs(teacher: FSRIR, sampler: ContextSampler, batches: int, batch: int,
                          progress: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """(M, d_model) decoder input tokens and (M, 2, F, T) output log magnitudes of the teacher
    on ``batches`` training batches."""
    tokens, outputs = [], []

    def hook(_module, args, out):  # noqa: ANN001, ANN202
        tokens.append(args[0].detach().clone())
        outputs.append(out.detach().clone())

    handle = teacher.spec_decoder.register_forward_hook(hook)
    teacher.eval()
    try:
        with torch.no_grad():
            for _ in tqdm(range(batches), desc="teacher outputs", disable=not progress):
                b = sampler.sample(batch)
                b.pop("target")
                teacher(**b)
    finally:
        handle.remove()
    return torch.cat(tokens), torch.cat(outputs)


def fit_decoder(decoder: BasisDecoder, tokens: torch.Tensor, outputs: torch.Tensor, steps: int,
                lr: float, seed: int, progress: bool = False) -> float:
    """Basis from the outputs' principal components, MLP fitted to their coefficients;
    returns the final mean squared log-magnitude error on the pairs (after the basis's own)."""
    coef = decoder.init_from_outputs(outputs)  # (M, R), about unit variance each
    # squared error in the coefficients, weighted by each basis row's squared norm, is the
    # squared error of the reconstructed log magnitude (the rows are orthogonal)
    weight = decoder.basis.detach().pow(2).sum(1) / decoder.basis.shape[1]  # (R,)
    opt = torch.optim.Adam(decoder.coef.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(steps, 1))
    gen = torch.Generator().manual_seed(seed)
    loss = torch.tensor(float("nan"))
    for _ in tqdm(range(steps), desc="decoder", disable=not progress):
        idx = torch.randint(len(tokens), (512,), generator=gen)
        loss = ((decoder.coef(tokens[idx]) - coef[idx]).pow(2) * weight).sum(1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
    with torch.no_grad():
        rec = decoder(tokens[:4096])
        return float((rec - outputs[:4096]).pow(2).mean())


def fit_encoders(student: FSRIR, teacher: FSRIR, sampler: ContextSampler, steps: int,
                 batch: int, lr: float, progress: bool = False) -> dict[str, float]:
    """The student's encoders fitted to the teacher's per-sample features; the last step's
    mean squared error per modality, and the teacher features' variance (for scale)."""
    params = list(student.echo_enc.parameters())
    if student.visual_enc is not None:
        params += list(student.visual_enc.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(steps, 1))
    student.train()
    teacher.eval()
    out: dict[str, float] = {}
    for _ in tqdm(range(steps), desc="encoders", disable=not progress):
        b = sampler.sample(batch)
        valid = b["ctx_mask"].reshape(-1)
        echo = b["ctx_echo"].reshape(-1, *b["ctx_echo"].shape[2:])[valid]
        rgbd = b["ctx_rgbd"].reshape(-1, *b["ctx_rgbd"].shape[2:])[valid]
        with torch.no_grad():
            want = teacher.encode_features(rgbd, echo)
        got = student.encode_features(rgbd, echo)
        losses = {k: (got[k] - want[k]).pow(2).mean() for k in want}
        opt.zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        opt.step()
        sched.step()
        out = {**{f"{k}_mse": float(v.detach()) for k, v in losses.items()},
               **{f"{k}_var": float(want[k].var()) for k in want}}
    student.eval()
    return out


def distill_renderer(a: DistillRendererArgs) -> dict[str, object]:
    from activerir.models.pretrained import CPU_WEIGHTS, resolve_weights

    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    path = CPU_WEIGHTS if a.teacher == "cpu" else resolve_weights(a.teacher)
    if path is None or not Path(path).exists():
        raise FileNotFoundError(f"--teacher {a.teacher!r}: no such FS-RIR checkpoint")
    teacher = load_checkpoint(path).model.eval()
    cfg = FSRIRConfig.preset_config(a.preset, spec_profile=teacher.config.spec_profile)
    if not cfg.dec_basis:
        raise ValueError(f"--preset {a.preset!r} has the convolutional decoder (dec_basis 0): "
                         "distillation learns a basis decoder; use cpu-lite or a preset with "
                         "dec_basis > 0")
    student = FSRIR(cfg)
    own = shared_weights(student, teacher)
    train = load_split("train", a.data_profile, a.root, a.num_train_scenes)
    val = load_split("val", a.data_profile, a.root, a.num_val_scenes)
    teacher.check_compatible(train[0].spec_profile)
    sampler = ContextSampler(train, max_context=a.max_context, seed=a.seed)
    t0 = time.perf_counter()
    tokens, outputs = collect_decoder_pairs(teacher, sampler, a.decoder_batches, a.batch,
                                            a.progress)
    dec_mse = fit_decoder(student.spec_decoder, tokens, outputs, a.decoder_steps, a.lr, a.seed,
                          a.progress)
    del tokens, outputs
    enc = fit_encoders(student, teacher, sampler, a.encoder_steps, a.batch, a.lr, a.progress)
    minutes = (time.perf_counter() - t0) / 60
    result = {"teacher": str(path), "teacher_digest": file_digest(path), "preset": a.preset,
              "learned": own, "decoder_log_mse": dec_mse, "encoders": enc,
              "minutes": round(minutes, 2),
              "val_stft_l1_teacher": validate(teacher, val, 20),
              "val_stft_l1_student": validate(student, val, 20), "args": asdict(a)}
    out = Path(a.out)
    save_checkpoint(out / "distilled.pt", student, None, 0,
                    {"distilled_from": result["teacher"],
                     "teacher_digest": result["teacher_digest"],
                     "distill": {k: v for k, v in result.items() if k != "args"},
                     "args": asdict(a), "train_minutes": round(minutes, 2)})
    write_json_atomic(out / "distill.json", result)
    return result


def cmd_distill_renderer(a: DistillRendererArgs) -> int:
    result = distill_renderer(a)
    print(json.dumps({k: v for k, v in result.items() if k != "learned"}))
    return 0
