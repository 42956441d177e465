"""Class vocabularies shared by every stage: shapes, weight classes and their indices.

The indices follow the published dataset's CSVs: ``ID`` is the shape index
(pant 0 … tshirt 4) and ``ID_W`` the weight index (light 0, medium 1, heavy 2).
"""

from __future__ import annotations

SHAPES: tuple[str, ...] = ("pant", "shirt", "sweater", "towel", "tshirt")
SHAPE_ABBREV = {"pant": "P", "shirt": "SH", "sweater": "SW", "towel": "TW", "tshirt": "TS"}
WEIGHT_CLASSES: tuple[str, ...] = ("light", "medium", "heavy")
TASK_CLASSES: dict[str, tuple[str, ...]] = {"shape": SHAPES, "weight": WEIGHT_CLASSES}
# the phases of a drop, in their order (cpdyn.capture_import.drop_truth.drop_phases labels each frame with one)
DROP_PHASES: tuple[str, ...] = ("approach", "lift", "hold", "fall", "settled")
TASK_COLUMN = {"shape": "shape", "weight": "weight_class"}  # the manifest column of each task's label
# The release CSVs spell the garment number as a word: pant_one ... pant_four.
NUMBER_WORDS = ("one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")

DEFAULT_WEIGHT_THRESHOLDS_G = (180.0, 300.0)


def classes_present(labels: dict[str, object]) -> dict[str, list[str]]:
    """Per task, its classes that occur in ``labels`` (task -> the label of every video or frame), in the task's
    order: chance and every class average are over these; a class the data lacks is left out and named."""
    return {task: [c for c in TASK_CLASSES[task] if c in set(values)] for task, values in labels.items()}


def weight_class_from_grams(grams: float, thresholds: tuple[float, float] = DEFAULT_WEIGHT_THRESHOLDS_G) -> str:
    """Discretise a garment's weight as the paper does.

    light < thresholds[0] <= medium <= thresholds[1] < heavy (grams). The paper
    says "between 180 g and 300 g" for medium, so both bounds belong to medium.
    """
    light_max, heavy_min = thresholds
    if not light_max < heavy_min:
        raise ValueError(f"weight thresholds must increase, got {thresholds}")
    if grams != grams or grams <= 0:
        raise ValueError(f"a garment's weight must be a positive number of grams, got {grams}")
    if grams < light_max:
        return "light"
    if grams <= heavy_min:
        return "medium"
    return "heavy"


def garment_id(shape: str, number: int) -> str:
    """``pant_1`` etc.: the garment's id as the release file names spell it."""
    return f"{shape}_{number}"
