"""Skeleton graph helpers for skeleton convolution and pooling (Aberman et al. 2020), on joints.

Each joint is one node carrying its channels; a pooled skeleton merges adjacent joints along chains.
"""

from __future__ import annotations

import numpy as np


def joint_distances(parents: tuple[int, ...] | list[int]) -> np.ndarray:
    """(J, J) number of bones on the tree path between every pair of joints."""
    J = len(parents)
    adj = [[] for _ in range(J)]
    for j, p in enumerate(parents):
        if p >= 0:
            adj[j].append(p)
            adj[p].append(j)
    dist = np.full((J, J), -1, dtype=np.int64)
    for s in range(J):
        dist[s, s] = 0
        frontier = [s]
        while frontier:
            nxt = []
            for u in frontier:
                for v in adj[u]:
                    if dist[s, v] < 0:
                        dist[s, v] = dist[s, u] + 1
                        nxt.append(v)
            frontier = nxt
    return dist


def pooling_groups(parents: tuple[int, ...] | list[int]) -> list[list[int]]:
    """Groups of joints merged by one skeleton pooling step, in an order where parents come first.

    Chains are split at every joint with other than one child; along each chain consecutive pairs merge
    and an odd joint stays alone. A branching joint (the root, say) stays a group of its own.
    """
    J = len(parents)
    children = [[c for c in range(J) if parents[c] == j] for j in range(J)]
    groups: list[list[int]] = []

    def walk_chain(start: int) -> None:
        chain = [start]
        while len(children[chain[-1]]) == 1:
            chain.append(children[chain[-1]][0])
        for k in range(0, len(chain), 2):
            groups.append(chain[k : k + 2])
        for c in children[chain[-1]]:
            walk_chain(c)

    root = parents.index(-1) if isinstance(parents, list) else list(parents).index(-1)
    if len(children[root]) == 1:
        walk_chain(root)
    else:
        groups.append([root])
        for c in children[root]:
            walk_chain(c)
    return groups


def pooled_parents(parents: tuple[int, ...] | list[int], groups: list[list[int]]) -> tuple[int, ...]:
    """Parent list of the pooled skeleton whose nodes are ``groups``."""
    owner = {j: g for g, members in enumerate(groups) for j in members}
    out = []
    for members in groups:
        p = parents[members[0]]
        out.append(-1 if p < 0 else owner[p])
    return tuple(out)


def pooling_matrix(groups: list[list[int]], num_joints: int) -> np.ndarray:
    """(G, J) averaging matrix: row g is 1/|group| on the group's joints."""
    m = np.zeros((len(groups), num_joints), dtype=np.float32)
    for g, members in enumerate(groups):
        m[g, members] = 1.0 / len(members)
    return m
