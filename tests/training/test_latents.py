import json

import pytest
import torch
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.model.latent_prior import DEFAULT_BANDWIDTH, LatentGaussian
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
    assert fitted["centres"] == 2 * 21 and fitted["bandwidth"] == DEFAULT_BANDWIDTH
    model, plain = load_checkpoint(out), load_checkpoint(tiny_checkpoint)
    assert model.latent_prior is not None and plain.latent_prior is None
    assert model.latent_prior.centres == 2 * 21
    assert float(model.latent_prior.bandwidth) == pytest.approx(DEFAULT_BANDWIDTH)
    z_fit, z_std = sample_latents(model, 3, seed=4), sample_latents(model, 3, seed=4, standard=True)
    assert torch.equal(z_std[0], sample_latents(plain, 3, seed=4)[0])  # N(0, I), as without the part
    assert not torch.allclose(z_fit[0], z_std[0])
    gen = torch.Generator().manual_seed(4)  # the same draws: the normals, then the picks
    torch.randn(3, z_std[0].shape[1], generator=gen), torch.randn(3, z_std[1].shape[1], generator=gen)
    picks = torch.randint(0, 2 * 21, (3,), generator=gen)
    expected = model.latent_prior.draw(*z_std, picks)
    assert torch.equal(z_fit[0], expected[0]) and torch.equal(z_fit[1], expected[1])

    gaussian = tmp_path / "gaussian.safetensors"
    args = ["train", "latent-prior", "--checkpoint", str(tiny_checkpoint), "--data", str(tiny_dataset)]
    r = CliRunner().invoke(app, [*args, "--out", str(gaussian), "--gaussian"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output.strip().splitlines()[-1])["centres"] == 0
    g_model = load_checkpoint(gaussian)
    assert g_model.latent_prior.centres == 0
    z_g = sample_latents(g_model, 3, seed=4)
    assert torch.equal(z_g[0], g_model.latent_prior.draw(*z_std)[0])


def test_a_kernel_density_draws_around_its_centres_with_the_scaled_covariance():
    g = torch.Generator().manual_seed(1)
    A = torch.randn(3, 3, generator=g)
    z = torch.randn(500, 3, generator=g) @ A.T
    for h in (0.0, 0.5):
        kde = LatentGaussian.fit(z, z[:, :2], centres=True, bandwidth=h)
        assert kde.centres == 500
        eps = torch.randn(20000, 3, generator=g)
        picks = torch.randint(0, 500, (20000,), generator=g)
        drawn, drawn_g = kde.draw(eps, eps[:, :2], picks)
        noise = drawn - z[picks]
        if h == 0.0:
            assert torch.equal(drawn, z[picks]) and torch.equal(drawn_g, z[picks, :2])
        else:
            torch.testing.assert_close(torch.cov(noise.T), h**2 * torch.cov(z.T), atol=0.05, rtol=0.1)
    with pytest.raises(ValueError, match="no centres"):
        LatentGaussian.fit(z, z[:, :2]).draw(eps, eps[:, :2], picks)
    with pytest.raises(ValueError, match="bandwidth"):
        LatentGaussian.fit(z, z[:, :2], centres=True, bandwidth=-1.0)


def test_the_command_default_bandwidth_is_the_library_default():
    import inspect

    from nemf_apps.cli.train import latent_prior

    assert inspect.signature(latent_prior).parameters["bandwidth"].default == DEFAULT_BANDWIDTH
