"""Stage 3 (placeholder until the KTO refinement lands): keep the shortcut path."""


def refine_path(planner, world, waypoints, base_duration):
    return None
