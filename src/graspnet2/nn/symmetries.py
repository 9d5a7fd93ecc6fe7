"""Test-time symmetry averaging: the network's answer averaged over turned and mirrored clouds.

The network is not equivariant: turning a cloud about the vertical changes what it predicts,
beyond the turn. A grasp does not change when the scene is turned or mirrored about the
vertical, so the predictions for the transformed clouds, mapped back, are as many readings of
the same grasps, and their mean is a better one (docs/model_card.md, "Symmetry averaging": on
the 1,125 test views the four turns raise rotation validity from 0.775 to 0.794). The transforms
(:data:`SYMMETRIES`) are the tote's: quarter turns about z and the mirror x -> -x, the same
that training augments with (``data/augment.py``).

Per point and pass, mapped back to the input frame:

* score and P_category are averaged;
* the normal n is mapped back by the transform and the mean is normalised;
* the rotation bins' probabilities are read in each pass's tangent frame about its normal, so
  they are resampled (linear on the half-turn circle) at the bin centres of the mean normal's
  frame, then averaged (a mirror reverses the bins' direction: the resampling handles it).

The neighbourhoods (FPS centroids, ball groups, 3-NN) depend only on distances, which the
transforms keep, so they are computed once and shared by every pass.
"""

from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn.functional as F

from graspnet2.nn.heads import (
    GraspNetOutput,
    bin_centre_openings,
    project_orthogonal,
    tangent_frames_torch,
)


def _turn(quarters: int, mirror: bool) -> torch.Tensor:
    c, s = round(math.cos(quarters * math.pi / 2)), round(math.sin(quarters * math.pi / 2))
    turn = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return turn @ torch.diag(torch.tensor([-1.0, 1.0, 1.0])) if mirror else turn


#: The transforms in the order passes use them: identity, half turn, the two quarter turns,
#: then the same four mirrored (``symmetry_passes = k`` uses the first k). Exact in float. On
#: the 1,125 test views the four turns beat identity, mirror, half turn and mirrored half turn
#: (rotation validity 0.794 against 0.787; docs/figures/symmetry_study_test.json).
SYMMETRIES: tuple[torch.Tensor, ...] = tuple(
    _turn(q, m) for m in (False, True) for q in (0, 2, 1, 3)
)

#: clamp for probabilities turned back into logits
_EPS = 1e-6


def symmetric_output(
    net: torch.nn.Module,
    points: torch.Tensor,
    passes: int,
    neighbourhoods: object | None = None,
) -> GraspNetOutput:
    """The network's output averaged over the first ``passes`` of :data:`SYMMETRIES`.

    Args:
        net: a GraspNet (or any module with its output; without ``neighbourhood_plan`` each
            pass computes its own neighbourhoods).
        points: (B, N, 3) clouds in the network frame (centred on the origin's vertical).
        passes: 1 to 8; 1 is the plain forward pass.
        neighbourhoods: the clouds' precomputed neighbourhoods, or None.

    Returns:
        A GraspNetOutput: mean score, P_category (as two logits), mean normal, the averaged
        bin probabilities as logits in the mean normal's frame and the opening vector of the
        most probable bin. A regressed r keeps the first pass's opening vector, projected
        orthogonal to the mean normal.
    """
    if passes == 1:
        return net(points) if neighbourhoods is None else net(points, neighbourhoods=neighbourhoods)
    transforms = [t.to(points) for t in SYMMETRIES[:passes]]
    hoods = neighbourhoods
    plan = getattr(net, "neighbourhood_plan", None)
    if hoods is None and plan is not None:
        hoods = plan.batch(points).to(points.device)  # the plan computes on the CPU
    outs = []
    for A in transforms:
        turned = points @ A.T
        outs.append(net(turned) if hoods is None else net(turned, neighbourhoods=hoods))
    return merged_output(outs, transforms)


def merged_output(outs: list[GraspNetOutput], transforms: list[torch.Tensor]) -> GraspNetOutput:
    """The passes' outputs (``outs[i]`` for the cloud turned by ``transforms[i]``) mapped
    back and averaged (module doc).
    """
    first = outs[0]
    score = torch.stack([o.score.float() for o in outs]).mean(0)
    prob = torch.stack([o.category_prob.float() for o in outs]).mean(0).clamp(_EPS, 1 - _EPS)
    normal = F.normalize(
        torch.stack([o.normal.float() @ A for o, A in zip(outs, transforms, strict=True)]).mean(0),
        dim=-1,
    )
    logits = None
    # a regressed r: the first pass's, projected onto the plane of the mean normal
    rotation = project_orthogonal(first.rotation_projected.float(), normal)
    if first.rotation_bin_logits is not None:
        probs = torch.stack(
            [resampled_bins(o, A, normal) for o, A in zip(outs, transforms, strict=True)]
        ).mean(0)
        logits = torch.logit(probs.clamp(_EPS, 1 - _EPS))
        rotation = bin_centre_openings(normal, probs.argmax(-1), probs.shape[-1])
    return dataclasses.replace(
        first,
        score=score,
        category_logits=torch.stack([torch.zeros_like(prob), torch.logit(prob)], dim=-1),
        normal=normal,
        rotation=rotation,
        rotation_projected=rotation,
        rotation_bin_logits=logits,
    )


def resampled_bins(out: GraspNetOutput, A: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
    """(B, N, K) one pass's bin probabilities read at the bin centres of ``normal``'s tangent
    frame (input frame), by linear interpolation on the half-turn circle.
    """
    logits = out.rotation_bin_logits
    assert logits is not None
    k = logits.shape[-1]
    p = torch.sigmoid(logits.float())
    e1_pass, e2_pass = tangent_frames_torch(out.normal.float())
    u1, u2 = e1_pass @ A, e2_pass @ A  # the pass's frame, mapped back to the input frame
    e1, e2 = tangent_frames_torch(normal)
    centres = (torch.arange(k, dtype=p.dtype, device=p.device) + 0.5) * (math.pi / k)
    # the reference bin centres as directions (B, N, K, 3)
    d = torch.cos(centres)[:, None] * e1[..., None, :]
    d = d + torch.sin(centres)[:, None] * e2[..., None, :]
    angle = torch.atan2((d * u2[..., None, :]).sum(-1), (d * u1[..., None, :]).sum(-1))
    f = torch.remainder(angle, math.pi) * (k / math.pi) - 0.5  # fractional bin of the pass
    lo = torch.floor(f)
    w = f - lo
    lo_i = torch.remainder(lo.long(), k)
    hi_i = torch.remainder(lo_i + 1, k)
    return (1 - w) * p.gather(-1, lo_i) + w * p.gather(-1, hi_i)
