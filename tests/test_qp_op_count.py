"""experiments.qp_op_count: the loop-body operation count of compiled HLO."""

import jax
import jax.numpy as jnp

from experiments.qp_op_count import loop_body_ops


def _hlo(n_dots: int) -> str:
    def f(x, M):
        def body(c):
            i, y = c
            for _ in range(n_dots):
                y = jnp.tanh(M @ y)
            return i + 1, y
        return jax.lax.while_loop(lambda c: c[0] < 5, body, (0, x))[1]
    x, M = jnp.ones(7), jnp.ones((7, 7))
    return jax.jit(f).lower(x, M).compile().as_text()


def test_counts_the_dots_of_the_while_body():
    one, three = loop_body_ops(_hlo(1)), loop_body_ops(_hlo(3))
    assert one["dot"] == 1
    assert three["dot"] == 3
    assert sum(three.values()) > sum(one.values())


def test_no_while_loop_gives_an_empty_count():
    hlo = jax.jit(lambda x: jnp.sin(x) * 2).lower(jnp.ones(3)).compile().as_text()
    assert sum(loop_body_ops(hlo).values()) == 0
