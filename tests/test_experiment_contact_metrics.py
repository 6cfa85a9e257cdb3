"""Contact metrics against values computed by hand."""

import numpy as np
import pytest

from morphsym.experiments.contact.metrics import (
    balanced_accuracy,
    confusion_matrix,
    contact_metrics,
    leg_f1,
)


def test_hand_computed_example():
    # states y = 8 RF + 4 LF + 2 RH + LH
    y_true = np.array([0, 6, 9, 15, 6, 6])
    y_pred = np.array([0, 6, 6, 15, 2, 7])
    m = contact_metrics(y_true, y_pred)
    # exact states: positions 0, 1, 3 -> 3 / 6
    assert m["acc"] == pytest.approx(0.5)
    # bits (RF, LF, RH, LH): true 0000 0110 1001 1111 0110 0110 ; pred 0000 0110 0110 1111 0010 0111
    # RF: t=[0,0,1,1,0,0] p=[0,0,0,1,0,0] -> tp 1 fp 0 fn 1 -> 2/3
    # LF: t=[0,1,0,1,1,1] p=[0,1,1,1,0,1] -> tp 3 fp 1 fn 1 -> 6/8
    # RH: t=[0,1,0,1,1,1] p=[0,1,1,1,1,1] -> tp 4 fp 1 fn 0 -> 8/9
    # LH: t=[0,0,1,1,0,0] p=[0,0,0,1,0,1] -> tp 1 fp 1 fn 1 -> 2/4
    assert m["f1_rf"] == pytest.approx(2 / 3)
    assert m["f1_lf"] == pytest.approx(0.75)
    assert m["f1_rh"] == pytest.approx(8 / 9)
    assert m["f1_lh"] == pytest.approx(0.5)
    assert m["mean_f1"] == pytest.approx((2 / 3 + 0.75 + 8 / 9 + 0.5) / 4)
    assert m["gap_front"] == pytest.approx(abs(0.75 - 2 / 3))
    assert m["gap_hind"] == pytest.approx(abs(0.5 - 8 / 9))
    # recall per present state: 0 -> 1, 6 -> 1/3, 9 -> 0, 15 -> 1 ; mean = (1 + 1/3 + 0 + 1) / 4
    assert m["balanced_acc"] == pytest.approx((1 + 1 / 3 + 0 + 1) / 4)
    assert balanced_accuracy(y_true, y_pred) == pytest.approx(m["balanced_acc"])
    assert leg_f1(y_true, y_pred)["LF"] == pytest.approx(0.75)


def test_confusion_matrix_counts():
    cm = confusion_matrix([0, 6, 9, 6], [0, 6, 6, 2])
    assert cm.shape == (16, 16) and cm.sum() == 4
    assert cm[0, 0] == 1 and cm[6, 6] == 1 and cm[9, 6] == 1 and cm[6, 2] == 1


def test_perfect_and_no_positive_legs():
    m = contact_metrics([0, 0], [0, 0])
    assert m["acc"] == 1.0 and m["mean_f1"] == 1.0 and m["balanced_acc"] == 1.0


def test_bad_input():
    with pytest.raises(ValueError, match="labels"):
        contact_metrics([0, 1], [0])
    with pytest.raises(ValueError, match="0..15"):
        contact_metrics([16], [0])
    with pytest.raises(ValueError, match="no labels"):
        contact_metrics([], [])
