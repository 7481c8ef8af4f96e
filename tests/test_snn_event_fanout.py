"""Geometry of the event engine's on-the-fly fan-out, checked against torch's own conv / pooling."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from snn.engines import _event_fanout as fo


def _columns(ip, W, iaux, n_in, n_out):
    """Dense [n_out, n_in] matrix rebuilt from the fan-out of every presynaptic element."""
    op_ip = np.asarray(ip, np.int64)[None]
    cap = fo.max_fanout(op_ip, 0)
    idx = np.empty(cap, np.int64)
    w = np.empty(cap, np.float64)
    M = np.zeros((n_out, n_in))
    for i in range(n_in):
        n = fo.fanout(op_ip, 0, W, iaux, i, 1.0, idx, w, 0)
        assert n <= cap
        np.add.at(M[:, i], idx[:n], w[:n])
    return M


def _torch_matrix(fn, in_shape):
    n_in = int(np.prod(in_shape))
    eye = torch.eye(n_in, dtype=torch.float64).reshape(n_in, *in_shape)
    out = fn(eye)
    return out.reshape(n_in, -1).T.numpy()


@pytest.mark.parametrize("cfg", [
    dict(c_in=2, c_out=3, h=7, w=6, k=(3, 3), s=(1, 1), p=(1, 1), d=(1, 1), g=1),
    dict(c_in=4, c_out=6, h=9, w=8, k=(3, 2), s=(2, 3), p=(1, 0), d=(1, 1), g=2),
    dict(c_in=2, c_out=2, h=8, w=8, k=(3, 3), s=(2, 1), p=(2, 1), d=(2, 2), g=2),
    dict(c_in=1, c_out=4, h=5, w=5, k=(5, 5), s=(1, 1), p=(0, 0), d=(1, 1), g=1),
])
def test_conv_fanout_matches_torch_conv2d(cfg):
    rng = np.random.default_rng(0)
    wt = rng.normal(size=(cfg["c_out"], cfg["c_in"] // cfg["g"], *cfg["k"]))
    wt[0, 0, 0, 0] = 0.0  # a zero weight is no synapse (left out of the tap table)
    ip, W, iaux = fo.make_conv_op(cfg["c_in"], cfg["h"], cfg["w"], wt, stride=cfg["s"], padding=cfg["p"],
                                  dilation=cfg["d"], groups=cfg["g"])
    ref = _torch_matrix(lambda x: F.conv2d(x, torch.from_numpy(wt), stride=cfg["s"], padding=cfg["p"],
                                           dilation=cfg["d"], groups=cfg["g"]),
                        (cfg["c_in"], cfg["h"], cfg["w"]))
    assert ref.shape == (ip[fo.K_NOUT], ip[fo.K_NIN])
    got = _columns(ip, W, iaux, ip[fo.K_NIN], ip[fo.K_NOUT])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("k,s,p", [((2, 2), (2, 2), (0, 0)), ((3, 3), (2, 2), (1, 1)), ((2, 3), (1, 2), (0, 1))])
def test_pool_fanout_matches_torch_sum_pool(k, s, p):
    c, h, w = 3, 7, 8
    ip, W, iaux = fo.make_conv_op(c, h, w, fo.pool_weight(c, k), stride=s, padding=p, groups=c)
    ref = _torch_matrix(lambda x: F.avg_pool2d(x, k, s, p, divisor_override=1), (c, h, w))
    got = _columns(ip, W, iaux, ip[fo.K_NIN], ip[fo.K_NOUT])
    np.testing.assert_array_equal(got, ref)


def test_dense_and_csr_fanout_equal_the_matrix():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(5, 7)) * (rng.random((5, 7)) < 0.4)
    ip, W = fo.make_dense_op(m, 0)
    np.testing.assert_array_equal(_columns(ip, W, np.zeros(1, np.int64), 7, 5), m)
    ip, W, aux = fo.make_csr_op(m, 0, 0)
    assert fo.max_fanout(ip[None], 0) == int((m != 0).sum(axis=0).max())
    np.testing.assert_array_equal(_columns(ip, W, aux, 7, 5), m)


def test_out_of_range_source_and_full_buffer_write_nothing_outside():
    ip, W, iaux = fo.make_conv_op(1, 4, 4, np.ones((2, 1, 3, 3)), padding=(1, 1))
    op_ip = ip[None]
    idx = np.full(4, -7, np.int64)
    w = np.zeros(4)
    assert fo.fanout(op_ip, 0, W, iaux, 16, 1.0, idx, w, 0) == 0
    assert fo.fanout(op_ip, 0, W, iaux, -1, 1.0, idx, w, 0) == 0
    assert fo.fanout(op_ip, 0, W, iaux, 5, 1.0, idx, w, 0) == 4  # 18 targets, room for 4
