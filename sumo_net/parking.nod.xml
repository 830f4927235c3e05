<?xml version="1.0" encoding="UTF-8"?>
<!-- A two-lane residential street with a kerbside parking lane on each side and one mid-block crosswalk: the nodes
     sit on the centre line (path-frame l = 1.75 m) at s = -40 m, s = 31.5 m (the crosswalk) and s = 100 m; the ego
     drives west -> east (+x), its lane's centre on y = 0. -->
<nodes>
    <node id="west"  x="-40.0" y="1.75" type="priority"/>
    <node id="xwalk" x="31.5"  y="1.75" type="priority"/>
    <node id="east"  x="100.0" y="1.75" type="priority"/>
</nodes>
