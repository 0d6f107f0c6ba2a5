"""The per-object memo and the circle contexts kept with it."""

from __future__ import annotations

import gc
from dataclasses import replace

import numpy as np

from dbbcal.identification import blocks
from dbbcal.identification.blocks import blocks_from_campaign, circle_context
from dbbcal.identification.context import motion_context
from dbbcal.identification.object_memo import ObjectMemo


class Owner:
    def __init__(self, a):
        self.a = a


def test_a_value_is_made_once_per_object_and_inputs():
    memo, made = ObjectMemo(), []
    o = Owner(np.zeros(3))

    def make():
        made.append(1)
        return len(made)

    assert memo.get(o, (o.a, None, 2.0), make) == 1
    assert memo.get(o, (o.a, None, 2.0), make) == 1          # kept
    assert memo.get(o, (o.a.copy(), None, 2.0), make) == 2   # another array: made again
    assert memo.get(o, (o.a.copy(), None, 2), make) == 3     # 2 is not 2.0's type
    other = Owner(o.a)
    assert memo.get(other, (o.a, None, 2.0), make) == 4      # another object
    assert len(memo) == 2


def test_an_entry_goes_with_its_object():
    memo = ObjectMemo()
    o = Owner(np.zeros(3))
    memo.get(o, (o.a,), lambda: "v")
    assert len(memo) == 1
    del o
    gc.collect()
    assert len(memo) == 0


def test_objects_without_weak_references_are_not_kept():
    memo, made = ObjectMemo(), []
    key = (1, 2)                     # a tuple takes no weak reference
    for _ in range(2):
        memo.get(key, (), lambda: made.append(1))
    assert len(made) == 2 and len(memo) == 0


def test_circle_context_is_shared_while_the_circle_holds_its_arrays(paper_base):
    c = paper_base.resolved().circles[0]
    first = circle_context(c)
    assert circle_context(c) is first
    again = paper_base.resolved().circles[0]
    assert again is c                # resolved copies share their circles
    moved = replace(c, joints_rad=c.joints_rad + 1e-3)
    other = circle_context(moved)
    assert other is not first
    fresh = blocks._circle_context(moved)
    for field in ("approach", "travel_rad"):
        np.testing.assert_array_equal(getattr(other, field), getattr(fresh, field))


def test_blocks_built_twice_are_alike(paper_base):
    camp = paper_base.resolved()
    blocks.CONTEXTS.clear()
    a = blocks_from_campaign(camp)
    b = blocks_from_campaign(camp)
    blocks.CONTEXTS.clear()
    c = blocks_from_campaign(camp)
    for x, y, z in zip(a, b, c, strict=True):
        assert x.context is y.context
        np.testing.assert_array_equal(x.context.approach, z.context.approach)
        np.testing.assert_array_equal(x.context.travel_rad, z.context.travel_rad)
    ctx = motion_context(camp.circles[0].joints_rad)
    assert ctx.approach.shape == a[0].context.approach.shape
