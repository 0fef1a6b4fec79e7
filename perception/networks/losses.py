"""Losses of the multi-output pick network (eq. 3.3) and SEA Net (eq. 5.3).

Pixel convention everywhere in ``perception``: (u, v) = (column, row), the
centre of pixel (u, v) at integer coordinates (OpenCV's convention).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def pixel_targets(keypoints_uv: torch.Tensor, height: int, width: int,
                  sigma_px: float | None = None) -> torch.Tensor:
    """Target distributions over the pixels, one per keypoint.

    Args:
        keypoints_uv: (N, k, 2) float, pixel coordinates in the logits' frame.
        height, width: size of the logits.
        sigma_px: None for one-hot targets at the rounded pixel (the thesis);
            else an isotropic Gaussian of this standard deviation centred at
            the sub-pixel location, normalised to sum 1.

    Returns:
        (N, k, H*W) float, each row sums to 1.
    """
    n, k, _ = keypoints_uv.shape
    if sigma_px is None:
        u = keypoints_uv[..., 0].round().long().clamp(0, width - 1)
        v = keypoints_uv[..., 1].round().long().clamp(0, height - 1)
        index = v * width + u
        return F.one_hot(index, height * width).to(keypoints_uv.dtype)
    if sigma_px <= 0:
        raise ValueError(f"sigma_px must be > 0, got {sigma_px}")
    us = torch.arange(width, dtype=keypoints_uv.dtype, device=keypoints_uv.device)
    vs = torch.arange(height, dtype=keypoints_uv.dtype, device=keypoints_uv.device)
    du2 = (us.view(1, 1, 1, width) - keypoints_uv[..., 0, None, None]) ** 2
    dv2 = (vs.view(1, 1, height, 1) - keypoints_uv[..., 1, None, None]) ** 2
    g = torch.exp(-(du2 + dv2) / (2.0 * sigma_px**2)).reshape(n, k, height * width)
    return g / g.sum(-1, keepdim=True).clamp_min(1e-12)


def multi_output_pick_loss(logits: torch.Tensor, keypoints_uv: torch.Tensor,
                           visible: torch.Tensor | None = None,
                           target_sigma_px: float | None = None) -> torch.Tensor:
    """Eq. 3.3: sum over channels of the image-wide pixel cross-entropy.

    Args:
        logits: (N, k, H, W) float, pre-softmax scores.
        keypoints_uv: (N, k, 2) float, target pixels in the logits' frame.
        visible: (N, k) bool or float mask; invisible keypoints add nothing.
        target_sigma_px: None for one-hot targets, else Gaussian targets.

    Returns:
        scalar: the per-image sum over channels, averaged over the batch.
    """
    n, k, h, w = logits.shape
    if keypoints_uv.shape != (n, k, 2):
        raise ValueError(f"keypoints_uv must have shape {(n, k, 2)}, got {tuple(keypoints_uv.shape)}")
    log_p = F.log_softmax(logits.reshape(n, k, h * w).float(), dim=-1)
    target = pixel_targets(keypoints_uv.float(), h, w, target_sigma_px)
    ce = -(target * log_p).sum(-1)  # (N, k)
    if visible is not None:
        ce = ce * visible.to(ce.dtype)
    return ce.sum(-1).mean()


def sea_net_loss(logits: torch.Tensor, class_logits: torch.Tensor, keypoints_uv: torch.Tensor,
                 labels: torch.Tensor, visible: torch.Tensor | None = None,
                 lam: float = 1.0, target_sigma_px: float | None = None
                 ) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 5.3: multi-output pick loss + lam * class cross-entropy (lam = 1 in the thesis).

    Args:
        logits: (N, k, H, W); class_logits: (N, k); keypoints_uv: (N, k, 2);
        labels: (N,) int64 class (= index of the channel that matters now).

    Returns:
        (total loss, {"pick": float, "class": float}).
    """
    pick = multi_output_pick_loss(logits, keypoints_uv, visible, target_sigma_px)
    cls = F.cross_entropy(class_logits.float(), labels.long())
    return pick + lam * cls, {"pick": float(pick.detach()), "class": float(cls.detach())}
