# A U open towards the start, the goal behind it: a local minimum for potential fields.
name: u_trap
