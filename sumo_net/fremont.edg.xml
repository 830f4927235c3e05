<?xml version="1.0" encoding="UTF-8"?>
<!-- One 3.6 m car lane per direction and a 2 m sidewalk on each side (sidewalkWidth makes lane 0 a sidewalk and
     removes pedestrians from the car lane). "wb" = westbound, the ego's direction of travel. -->
<edges>
    <edge id="wb_approach" from="east"  to="xwalk" numLanes="1" speed="10.0" width="3.6" sidewalkWidth="2.0"/>
    <edge id="wb_exit"     from="xwalk" to="west"  numLanes="1" speed="10.0" width="3.6" sidewalkWidth="2.0"/>
    <edge id="eb_approach" from="west"  to="xwalk" numLanes="1" speed="10.0" width="3.6" sidewalkWidth="2.0"/>
    <edge id="eb_exit"     from="xwalk" to="east"  numLanes="1" speed="10.0" width="3.6" sidewalkWidth="2.0"/>
</edges>
