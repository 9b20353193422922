# A 200 m wide, 10 m thick wall square across the track.
name: wall
