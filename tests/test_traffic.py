"""The bounce traffic model (``framework.harness.models.traffic``), by hand on tiny trees."""

from framework.harness.models.traffic import bounce_bytes


def test_one_leaf_patch_ar():
    # gather: fill 12 + link (4 + 4 + 4 weight + 1 kind + 12 source + 24 read-modify-write);
    # local: Lin read, Lout written, C_b read. No inner patches: no push, no pull.
    assert bounce_bytes(1, 1, 1, 1, method_iv=False) == 12 + (12 + 1 + 12 + 24) + (24 + 4)


def test_one_split_face_iv_float4():
    # 5 patches (a face and its 4 children), 2 bins each, 3 links, float4 bins.
    nb, links = 2, 3
    gather = 5 * nb * (16 + 4) + links * (12 + 4 + 32 + 4)
    push = 1 * nb * (4 + 16 + 4 + 4 * (4 + 16 + 4))
    local = 4 * nb * (32 + 4)
    pull = 1 * nb * (4 + 5 * 16)
    got = bounce_bytes(links, 5, 1, nb, method_iv=True, bin_bytes=16)
    assert got == gather + push + local + pull


def test_link_creation_bytes_by_hand():
    from framework.harness.models.traffic import link_creation_bytes

    # rounds of 10 and 4 queued links; 6 final links; TREE of 20 nodes, NP 5; AR.
    moved = link_creation_bytes([10, 4], refined_links=6, tree_size=20, num_patches=5,
                                recoded_links=6, method_iv=False)
    assert moved["oracle"] == 14 * (8 + 2 * 20 + 4)
    assert moved["scan"] == 14 * 12
    assert moved["refine"] == 14 * 20 + (4 + 6) * 8
    assert moved["mark_used_patches"] == 6 * 16 + 20 * 4
    assert moved["compute_topology"] == 20 * 16 + 5 * 16
    assert moved["bin_search"] == 6 * 36 and moved["recode_links"] == 6 * 37
    assert "write_minimum" not in moved
    iv = link_creation_bytes([10, 4], 6, 20, 5, 6, method_iv=True)
    assert iv["compact_links"] == 6 * (12 + 2 * 17)


def test_floor_table_needs_queue_lengths():
    import pandas as pd

    from framework.report.bandwidth_floor import stage_bytes

    point = pd.Series({"queue_lengths": "10;4", "push_down": 0, "NL_before_reduction": 6,
                       "tree_size": 20, "NP": 5, "method": "ar"})
    assert stage_bytes(point)["scan"] == 14 * 12
    assert stage_bytes(point.copy().replace({"10;4": float("nan")})) is None
    pushed = point.copy()
    pushed["push_down"] = 1
    assert stage_bytes(pushed) is None
