"""The mission: configuration, ephemeris, scanning law, focal plane, and
the ring table joined with the ephemeris (planet directions at each ring's
own epoch)."""
