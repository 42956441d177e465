import numpy as np
import pytest

from cpdyn.continuous import ConfusionCounts, moving_average, sequence_decision, sequence_scores


def test_moving_average_against_a_hand_computed_example():
    p = np.array([[0.6, 0.4], [0.2, 0.8], [0.1, 0.9]])
    # MA_1 = (.6,.4); MA_2 = (.4,.6); MA_3 = (.3,.7)
    assert moving_average(p) == pytest.approx(np.array([[0.6, 0.4], [0.4, 0.6], [0.3, 0.7]]))
    # scores = mean of the MAs = (1.3/3, 1.7/3)
    assert sequence_scores(p) == pytest.approx([1.3 / 3, 1.7 / 3])
    assert sequence_decision(p) == 1


def test_the_decision_weighs_early_windows_more_than_a_plain_mean():
    # plain mean of windows favours class 1 (0.55), the mean of MAs favours class 0
    p = np.array([[1.0, 0.0], [0.3, 0.7], [0.3, 0.7], [0.2, 0.8]])
    assert p.mean(0)[1] > p.mean(0)[0]
    assert sequence_decision(p) == 0


def test_confusion_counts():
    cc = ConfusionCounts(("light", "medium", "heavy"))
    cc.add(["light", "light", "medium", "heavy", "heavy"], ["light", "heavy", "heavy", "heavy", "heavy"])
    cc.add(1, 1)
    assert cc.counts.tolist() == [[1, 0, 1], [0, 1, 1], [0, 0, 2]]
    assert cc.accuracy() == pytest.approx(4 / 6)
    assert cc.per_class_accuracy() == {"light": 0.5, "medium": 0.5, "heavy": 1.0}
    assert cc.row_normalised()[0].tolist() == [0.5, 0.0, 0.5]
    with pytest.raises(ValueError):
        cc.add([0, 1], [0])
