"""Pictures of motions and of the model's latent space, for people: the latent map (``latent_map``:
sliding windows encoded and projected to 3D with UMAP, as an interactive HTML plot and a PNG) and the
quick looks (``filmstrip``: poses side by side with foot speed below, and animated stick figures).

Only the applications draw: ``nemf_core`` never imports matplotlib, plotly or umap.
"""
