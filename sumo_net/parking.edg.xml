<?xml version="1.0" encoding="UTF-8"?>
<!-- Each direction: a 2 m sidewalk (lane 0), a 2.4 m kerbside parking lane (lane 1: only the parked vehicles' class,
     custom1, may stand there; SUMO's traffic never drives in it) and a 3.5 m car lane (lane 2). 30 km/h.
     "eb" = eastbound, the ego's direction of travel. -->
<edges>
    <edge id="eb_approach" from="west"  to="xwalk" numLanes="3" speed="8.33">
        <lane index="0" allow="pedestrian" width="2.0"/>
        <lane index="1" allow="custom1" width="2.4"/>
        <lane index="2" allow="passenger" width="3.5"/>
    </edge>
    <edge id="eb_exit" from="xwalk" to="east" numLanes="3" speed="8.33">
        <lane index="0" allow="pedestrian" width="2.0"/>
        <lane index="1" allow="custom1" width="2.4"/>
        <lane index="2" allow="passenger" width="3.5"/>
    </edge>
    <edge id="wb_approach" from="east" to="xwalk" numLanes="3" speed="8.33">
        <lane index="0" allow="pedestrian" width="2.0"/>
        <lane index="1" allow="custom1" width="2.4"/>
        <lane index="2" allow="passenger" width="3.5"/>
    </edge>
    <edge id="wb_exit" from="xwalk" to="west" numLanes="3" speed="8.33">
        <lane index="0" allow="pedestrian" width="2.0"/>
        <lane index="1" allow="custom1" width="2.4"/>
        <lane index="2" allow="passenger" width="3.5"/>
    </edge>
</edges>
