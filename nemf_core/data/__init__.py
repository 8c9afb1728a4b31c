"""Datasets: reading BVH collections, splitting by file, building training arrays, statistics."""
