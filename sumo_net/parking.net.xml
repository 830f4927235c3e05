<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-17T14:08:55.229703+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="parking.nod.xml"/>
        <edge-files value="parking.edg.xml"/>
        <connection-files value="parking.con.xml"/>
    </input>

    <output>
        <output-file value="/work/main/sumo_net/parking.net.xml"/>
        <output.street-names value="false"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
        <opposites.guess value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-40.00,1.75,100.00,1.75" origBoundary="-40.00,1.75,100.00,1.75" projParameter="!"/>

    <edge id=":east_w0" function="walkingarea">
        <lane id=":east_w0_0" index="0" allow="pedestrian" speed="2.78" length="13.80" width="2.00" shape="100.00,7.65 100.00,9.65 100.00,-6.15 100.00,-4.15"/>
    </edge>
    <edge id=":west_w0" function="walkingarea">
        <lane id=":west_w0_0" index="0" allow="pedestrian" speed="2.78" length="13.80" width="2.00" shape="-40.00,-4.15 -40.00,-6.15 -40.00,9.65 -40.00,7.65"/>
    </edge>
    <edge id=":xwalk_0" function="internal">
        <lane id=":xwalk_0_0" index="0" allow="custom1" speed="8.33" length="3.00" width="2.40" shape="33.00,6.45 30.00,6.45"/>
        <lane id=":xwalk_0_1" index="1" allow="passenger" speed="8.33" length="3.00" width="3.50" shape="33.00,3.50 30.00,3.50">
            <neigh lane=":xwalk_2_1"/>
        </lane>
    </edge>
    <edge id=":xwalk_2" function="internal">
        <lane id=":xwalk_2_0" index="0" allow="custom1" speed="8.33" length="3.00" width="2.40" shape="30.00,-2.95 33.00,-2.95"/>
        <lane id=":xwalk_2_1" index="1" allow="passenger" speed="8.33" length="3.00" width="3.50" shape="30.00,0.00 33.00,0.00">
            <neigh lane=":xwalk_0_1"/>
        </lane>
    </edge>
    <edge id=":xwalk_c0" function="crossing" crossingEdges="wb_exit eb_approach">
        <lane id=":xwalk_c0_0" index="0" allow="pedestrian" speed="2.78" length="11.80" width="3.00" shape="31.50,7.65 31.50,-4.15" outlineShape="30.00,7.75 30.00,-4.25 33.00,-4.90 33.00,-6.15 30.00,-6.15 30.00,-4.15 33.00,-4.15 33.00,7.65"/>
    </edge>
    <edge id=":xwalk_w0" function="walkingarea">
        <lane id=":xwalk_w0_0" index="0" allow="pedestrian" speed="2.78" length="2.20" width="3.00" shape="33.00,7.65 30.00,7.65 30.00,9.65 33.00,9.65 33.00,7.65"/>
    </edge>
    <edge id=":xwalk_w1" function="walkingarea">
        <lane id=":xwalk_w1_0" index="0" allow="pedestrian" speed="2.78" length="2.20" width="3.00" shape="33.00,-4.15 33.00,-6.15 30.00,-6.15 30.00,-4.15 33.00,-4.15"/>
    </edge>

    <edge id="eb_approach" from="west" to="xwalk" priority="-1">
        <lane id="eb_approach_0" index="0" allow="pedestrian" speed="8.33" length="70.00" width="2.00" shape="-40.00,-5.15 30.00,-5.15"/>
        <lane id="eb_approach_1" index="1" allow="custom1" speed="8.33" length="70.00" width="2.40" shape="-40.00,-2.95 30.00,-2.95"/>
        <lane id="eb_approach_2" index="2" allow="passenger" speed="8.33" length="70.00" width="3.50" shape="-40.00,0.00 30.00,0.00">
            <neigh lane="wb_exit_2"/>
        </lane>
    </edge>
    <edge id="eb_exit" from="xwalk" to="east" priority="-1">
        <lane id="eb_exit_0" index="0" allow="pedestrian" speed="8.33" length="67.00" width="2.00" shape="33.00,-5.15 100.00,-5.15"/>
        <lane id="eb_exit_1" index="1" allow="custom1" speed="8.33" length="67.00" width="2.40" shape="33.00,-2.95 100.00,-2.95"/>
        <lane id="eb_exit_2" index="2" allow="passenger" speed="8.33" length="67.00" width="3.50" shape="33.00,0.00 100.00,0.00">
            <neigh lane="wb_approach_2"/>
        </lane>
    </edge>
    <edge id="wb_approach" from="east" to="xwalk" priority="-1">
        <lane id="wb_approach_0" index="0" allow="pedestrian" speed="8.33" length="67.00" width="2.00" shape="100.00,8.65 33.00,8.65"/>
        <lane id="wb_approach_1" index="1" allow="custom1" speed="8.33" length="67.00" width="2.40" shape="100.00,6.45 33.00,6.45"/>
        <lane id="wb_approach_2" index="2" allow="passenger" speed="8.33" length="67.00" width="3.50" shape="100.00,3.50 33.00,3.50">
            <neigh lane="eb_exit_2"/>
        </lane>
    </edge>
    <edge id="wb_exit" from="xwalk" to="west" priority="-1">
        <lane id="wb_exit_0" index="0" allow="pedestrian" speed="8.33" length="70.00" width="2.00" shape="30.00,8.65 -40.00,8.65"/>
        <lane id="wb_exit_1" index="1" allow="custom1" speed="8.33" length="70.00" width="2.40" shape="30.00,6.45 -40.00,6.45"/>
        <lane id="wb_exit_2" index="2" allow="passenger" speed="8.33" length="70.00" width="3.50" shape="30.00,3.50 -40.00,3.50">
            <neigh lane="eb_approach_2"/>
        </lane>
    </edge>

    <junction id="east" type="dead_end" x="100.00" y="1.75" incLanes="eb_exit_0 eb_exit_1 eb_exit_2" intLanes="" shape="100.00,1.75 100.00,-6.15 100.00,1.75"/>
    <junction id="west" type="dead_end" x="-40.00" y="1.75" incLanes="wb_exit_0 wb_exit_1 wb_exit_2" intLanes="" shape="-40.00,1.75 -40.00,9.65 -40.00,1.75"/>
    <junction id="xwalk" type="priority" x="31.50" y="1.75" incLanes="wb_approach_0 wb_approach_1 wb_approach_2 eb_approach_0 eb_approach_1 eb_approach_2 :xwalk_w0_0" intLanes=":xwalk_0_0 :xwalk_0_1 :xwalk_2_0 :xwalk_2_1 :xwalk_c0_0" shape="33.00,9.65 33.00,-6.15 30.00,-6.15 30.00,9.65">
        <request index="0" response="10000" foes="10000" cont="0"/>
        <request index="1" response="10000" foes="10000" cont="0"/>
        <request index="2" response="10000" foes="10000" cont="0"/>
        <request index="3" response="10000" foes="10000" cont="0"/>
        <request index="4" response="00000" foes="01111" cont="0"/>
    </junction>

    <connection from="eb_approach" to="eb_exit" fromLane="1" toLane="1" via=":xwalk_2_0" dir="s" state="m"/>
    <connection from="eb_approach" to="eb_exit" fromLane="2" toLane="2" via=":xwalk_2_1" dir="s" state="m"/>
    <connection from="wb_approach" to="wb_exit" fromLane="1" toLane="1" via=":xwalk_0_0" dir="s" state="m"/>
    <connection from="wb_approach" to="wb_exit" fromLane="2" toLane="2" via=":xwalk_0_1" dir="s" state="m"/>

    <connection from=":xwalk_0" to="wb_exit" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":xwalk_0" to="wb_exit" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":xwalk_2" to="eb_exit" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":xwalk_2" to="eb_exit" fromLane="1" toLane="2" dir="s" state="M"/>

    <connection from=":east_w0" to="wb_approach" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="eb_exit" to=":east_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":west_w0" to="eb_approach" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="wb_exit" to=":west_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":xwalk_c0" to=":xwalk_w1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":xwalk_w0" to=":xwalk_c0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":xwalk_w0" to="wb_exit" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="wb_approach" to=":xwalk_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":xwalk_w1" to="eb_exit" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="eb_approach" to=":xwalk_w1" fromLane="0" toLane="0" dir="s" state="M"/>
</net>
