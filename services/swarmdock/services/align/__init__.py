"""The align service: the pan fine-alignment (dock housing found in frames) as a perception output."""
