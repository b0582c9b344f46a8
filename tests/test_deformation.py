"""The deformation's Python surface: numpy in, numpy out, shapes and order by id.
(The numerics are tested in C++: cpp/tests/deformation_test.cpp.)"""

import numpy as np
import pytest
import scipy.sparse

import dcdc


@pytest.fixture(scope="module")
def paper():
    s = dcdc.load_scenario("paper")
    return s, s.deformation()


def test_positions_shape_dtype_and_order(paper):
    s, d = paper
    params = d.reference_parameters()
    assert params.shape == (d.num_parameters,) and params.dtype == np.float64
    t = np.linspace(0, 60, 11)
    p = d.positions(params, t)
    assert p.shape == (11, 16, 3) and p.dtype == np.float64 and p.flags.c_contiguous
    # reference weights, alpha = 1: p_i(t) = a_i + d(t), ordered by id
    expected = s.team.references.T[None, :, :] + s.path.evaluate(t)[:, None, :]
    np.testing.assert_allclose(p, expected, atol=1e-11)
    for order in range(1, 5):
        assert d.derivative(params, t, order).shape == (11, 16, 3)


def test_scalar_time_and_lists_are_accepted(paper):
    _, d = paper
    params = d.reference_parameters()
    assert d.positions(params, 12.0).shape == (1, 16, 3)
    assert d.positions(params, [0, 1, 2]).shape == (3, 16, 3)


def test_bad_calls_raise_value_errors(paper):
    _, d = paper
    params = d.reference_parameters()
    with pytest.raises(ValueError, match="parameter vector has 3 entries"):
        d.positions(np.zeros(3), [0.0])
    with pytest.raises(IndexError, match="outside"):
        d.positions(params, [61.0])
    with pytest.raises(ValueError, match="order"):
        d.derivative(params, [1.0], 7)


def test_jacobian_is_scipy_sparse_and_matches_a_step(paper):
    _, d = paper
    params = d.reference_parameters()
    jac = d.jacobian(params, 20.0)
    assert scipy.sparse.issparse(jac) and jac.shape == (48, d.num_parameters)
    rng = np.random.default_rng(1)
    step = 1e-7 * rng.standard_normal(d.num_parameters)
    change = (d.positions(params + step, [20.0]) - d.positions(params, [20.0])).reshape(-1)
    np.testing.assert_allclose(jac @ step, change, atol=1e-12)


def test_weights_views(paper):
    s, d = paper
    params = d.reference_parameters()
    assert np.allclose(d.alphas(params, 5.0), [1, 1, 1])
    betas = d.betas(params, 5.0)
    assert len(betas) == len(s.team.followers)
    assert d.max_constraint_violation(params) == 0.0


def test_team_error_carries_agent_and_key():
    spec = dcdc.TeamSpec(
        agents=[dcdc.AgentSpec(1, [1.0, 0, 0]), dcdc.AgentSpec(2, [0.0, 0, 0]),
                dcdc.AgentSpec(3, None, [1, 2], [0.9, 0.1])],
        boundary_leaders=[1], core_leader=2,
        follower_layers=[dcdc.LayerSpec([3], 0.2, 0.8)])
    with pytest.raises(dcdc.TeamError) as info:
        dcdc.Team(spec)
    assert info.value.agent == 3 and info.value.key == "weights"
    assert "weight 0.9" in str(info.value)
    assert isinstance(info.value, ValueError)
