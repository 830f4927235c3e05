<?xml version="1.0" encoding="UTF-8"?>
<!-- Fremont Road (Stanford) as in the study's overhead figures: a straight two-lane road in the study's absolute
     world frame (x = East, y = North, metres). The nodes sit on the centre line (path-frame l = 1.8 m) at
     s = -40 m (east end), s = 21 m (mid-block crosswalk) and s = 100 m (west end); the ego drives east -> west.
     Generated numbers: P0 + s*u + 1.8*n with P0 = (-101.7906, -157.4858), u = (-0.950362, -0.311146). -->
<nodes>
    <node id="east"  x="-63.2161"  y="-146.7506" type="priority"/>
    <node id="xwalk" x="-121.1881" y="-165.7305" type="priority"/>
    <node id="west"  x="-196.2667" y="-190.3111" type="priority"/>
</nodes>
