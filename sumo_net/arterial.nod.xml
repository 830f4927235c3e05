<?xml version="1.0" encoding="UTF-8"?>
<!-- A four-lane urban arterial, two 3.5 m lanes each way, with a marked mid-block crosswalk and no signals (the
     multi-lane uncontrolled crossing). The nodes sit on the centre line (path-frame l = 5.25 m) at s = -160 m,
     s = 41.5 m (the crosswalk) and s = 140 m; the ego drives west -> east (+x) in the right lane, its centre on y = 0. -->
<nodes>
    <node id="west"  x="-160.0" y="5.25" type="priority"/>
    <node id="xwalk" x="41.5"  y="5.25" type="priority"/>
    <node id="east"  x="140.0" y="5.25" type="priority"/>
</nodes>
