//! The reference plans, shared by the TO's tests and benches.

/// (task, fixture): the kinematically feasible reference plans.
pub const PLANS: &[(&str, &str)] = &[
    ("banana/default/grasp_banana", "banana.py"),
    (
        "parkour_pick_place_2/default/place_box_on_table",
        "parkour_pick_place_2.py",
    ),
    (
        "parkour_pick_place_1/default/box_on_platform",
        "parkour_pick_place_1.py",
    ),
    (
        "climb_table_box/default/on_table_with_box",
        "climb_table_box.py",
    ),
    (
        "long_distance_pick_place/default/box_on_far_table",
        "long_distance_pick_place.py",
    ),
    ("box_stacking/default/stack_three", "box_stacking.py"),
    (
        "move_through_clutter/default/reach_exit",
        "move_through_clutter.py",
    ),
    (
        "under_table_pick_place/default/box_from_under_table",
        "under_table_pick_place.py",
    ),
];
