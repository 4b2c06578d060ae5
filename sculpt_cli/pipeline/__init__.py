"""The stages of a blend: fit the flow, make frames, measure, export."""
