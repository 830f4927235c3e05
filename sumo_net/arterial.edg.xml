<?xml version="1.0" encoding="UTF-8"?>
<!-- Two 3.5 m car lanes per direction and a 2 m sidewalk on each side (sidewalkWidth makes lane 0 a sidewalk), 50 km/h.
     "eb" = eastbound, the ego's direction of travel. -->
<edges>
    <edge id="eb_approach" from="west"  to="xwalk" numLanes="2" speed="13.89" width="3.5" sidewalkWidth="2.0"/>
    <edge id="eb_exit"     from="xwalk" to="east"  numLanes="2" speed="13.89" width="3.5" sidewalkWidth="2.0"/>
    <edge id="wb_approach" from="east"  to="xwalk" numLanes="2" speed="13.89" width="3.5" sidewalkWidth="2.0"/>
    <edge id="wb_exit"     from="xwalk" to="west"  numLanes="2" speed="13.89" width="3.5" sidewalkWidth="2.0"/>
</edges>
