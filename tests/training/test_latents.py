import json

import pytest
import torch
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.model.latent_prior import LatentGaussian
from nemf_core.tasks.sample import sample_latents


def test_a_fitted_gaussian_has_the_latents_mean_and_covariance():
    g = torch.Generator().manual_seed(0)
    A = torch.randn(3, 3, generator=g)
    z = torch.randn(4000, 3, generator=g) @ A.T + torch.tensor([1.0, -2.0, 0.5])
    fit = LatentGaussian.fit(z, z[:, :2])
    eps = torch.randn(20000, 3, generator=g)
    drawn, _ = fit.draw(eps, eps[:, :2])
    torch.testing.assert_close(drawn.mean(0), z.mean(0), atol=0.05, rtol=0)
    torch.testing.assert_close(torch.cov(drawn.T), torch.cov(z.T), atol=0.1, rtol=0.05)


@pytest.mark.slow
def test_the_latent_prior_command_adds_the_part_and_sampling_draws_from_it(
    tiny_checkpoint, tiny_dataset, tmp_path
):
    out = tmp_path / "with_latents.safetensors"
    r = CliRunner().invoke(
        app,
        [
            "train",
            "latent-prior",
            "--checkpoint",
            str(tiny_checkpoint),
            "--data",
            str(tiny_dataset),
            "--out",
            str(out),
            "--mirror",
        ],
    )
    assert r.exit_code == 0, r.output
    fitted = json.loads(r.output.strip().splitlines()[-1])
    assert fitted["clips"] == 2 * 21 and fitted["mirror"] is True
    model, plain = load_checkpoint(out), load_checkpoint(tiny_checkpoint)
    assert model.latent_prior is not None and plain.latent_prior is None
    z_fit, z_std = sample_latents(model, 3, seed=4), sample_latents(model, 3, seed=4, standard=True)
    assert torch.equal(z_std[0], sample_latents(plain, 3, seed=4)[0])  # N(0, I), as without the part
    assert not torch.allclose(z_fit[0], z_std[0])
    expected = model.latent_prior.draw(*z_std)
    assert torch.equal(z_fit[0], expected[0]) and torch.equal(z_fit[1], expected[1])
