"""The bounce traffic model (``framework.traffic``), by hand on tiny trees."""

from framework.traffic import bounce_bytes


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
