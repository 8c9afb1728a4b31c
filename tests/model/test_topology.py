import numpy as np

from nemf_core.model.topology import joint_distances, pooled_parents, pooling_groups, pooling_matrix

SMPL = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)


def pooled_sizes(parents, steps):
    sizes = [len(parents)]
    for _ in range(steps):
        groups = pooling_groups(parents)
        parents = pooled_parents(parents, groups)
        sizes.append(len(parents))
    return sizes


def test_smpl_pools_24_14_9_7_as_in_the_paper():
    assert pooled_sizes(SMPL, 3) == [24, 14, 9, 7]


def test_pooling_merges_pairs_along_chains_and_keeps_branching_joints():
    chain = (-1, 0, 1, 2, 3)  # root with a single chain of 5 joints
    assert pooling_groups(chain) == [[0, 1], [2, 3], [4]]
    star = (-1, 0, 0, 0)
    assert pooling_groups(star) == [[0], [1], [2], [3]]


def test_pooled_parents_precede_children_and_matrix_averages():
    groups = pooling_groups(SMPL)
    parents = pooled_parents(SMPL, groups)
    assert parents[0] == -1 and all(0 <= p < g for g, p in enumerate(parents) if g)
    m = pooling_matrix(groups, 24)
    np.testing.assert_allclose(m.sum(axis=1), 1.0)
    assert sorted(j for g in groups for j in g) == list(range(24))


def test_joint_distances_count_bones():
    d = joint_distances((-1, 0, 1, 0))
    assert d[2, 3] == 3 and d[1, 3] == 2 and (np.diag(d) == 0).all() and (d == d.T).all()
