"""Dataset card templates: `dataset_card.md` (shared frame) and one `<task>.md` per task."""
