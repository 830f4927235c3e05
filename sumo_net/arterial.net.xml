<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-17T14:33:11.997974+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="arterial.nod.xml"/>
        <edge-files value="arterial.edg.xml"/>
        <connection-files value="arterial.con.xml"/>
    </input>

    <output>
        <output-file value="/work/main/sumo_net/arterial.net.xml"/>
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

    <location netOffset="0.00,0.00" convBoundary="-160.00,5.25,140.00,5.25" origBoundary="-160.00,5.25,140.00,5.25" projParameter="!"/>

    <edge id=":east_w0" function="walkingarea">
        <lane id=":east_w0_0" index="0" allow="pedestrian" speed="2.78" length="16.00" width="2.00" shape="140.00,12.25 140.00,14.25 140.00,-3.75 140.00,-1.75"/>
    </edge>
    <edge id=":west_w0" function="walkingarea">
        <lane id=":west_w0_0" index="0" allow="pedestrian" speed="2.78" length="16.00" width="2.00" shape="-160.00,-1.75 -160.00,-3.75 -160.00,14.25 -160.00,12.25"/>
    </edge>
    <edge id=":xwalk_0" function="internal">
        <lane id=":xwalk_0_0" index="0" disallow="pedestrian" speed="13.89" length="3.00" width="3.50" shape="43.00,10.50 40.00,10.50"/>
        <lane id=":xwalk_0_1" index="1" disallow="pedestrian" speed="13.89" length="3.00" width="3.50" shape="43.00,7.00 40.00,7.00">
            <neigh lane=":xwalk_2_1"/>
        </lane>
    </edge>
    <edge id=":xwalk_2" function="internal">
        <lane id=":xwalk_2_0" index="0" disallow="pedestrian" speed="13.89" length="3.00" width="3.50" shape="40.00,0.00 43.00,0.00"/>
        <lane id=":xwalk_2_1" index="1" disallow="pedestrian" speed="13.89" length="3.00" width="3.50" shape="40.00,3.50 43.00,3.50">
            <neigh lane=":xwalk_0_1"/>
        </lane>
    </edge>
    <edge id=":xwalk_c0" function="crossing" crossingEdges="wb_exit eb_approach">
        <lane id=":xwalk_c0_0" index="0" allow="pedestrian" speed="2.78" length="14.00" width="3.00" shape="41.50,12.25 41.50,-1.75" outlineShape="40.00,12.35 40.00,-1.85 43.00,-1.75 43.00,-3.75 40.00,-3.75 40.00,-1.75 43.00,-1.75 43.00,12.25"/>
    </edge>
    <edge id=":xwalk_w0" function="walkingarea">
        <lane id=":xwalk_w0_0" index="0" allow="pedestrian" speed="2.78" length="2.20" width="3.00" shape="43.00,12.25 40.00,12.25 40.00,14.25 43.00,14.25 43.00,12.25"/>
    </edge>
    <edge id=":xwalk_w1" function="walkingarea">
        <lane id=":xwalk_w1_0" index="0" allow="pedestrian" speed="2.78" length="2.20" width="3.00" shape="43.00,-1.75 43.00,-3.75 40.00,-3.75 40.00,-1.75 43.00,-1.75"/>
    </edge>

    <edge id="eb_approach" from="west" to="xwalk" priority="-1">
        <lane id="eb_approach_0" index="0" allow="pedestrian" speed="13.89" length="200.00" width="2.00" shape="-160.00,-2.75 40.00,-2.75"/>
        <lane id="eb_approach_1" index="1" disallow="pedestrian" speed="13.89" length="200.00" width="3.50" shape="-160.00,0.00 40.00,0.00"/>
        <lane id="eb_approach_2" index="2" disallow="pedestrian" speed="13.89" length="200.00" width="3.50" shape="-160.00,3.50 40.00,3.50">
            <neigh lane="wb_exit_2"/>
        </lane>
    </edge>
    <edge id="eb_exit" from="xwalk" to="east" priority="-1">
        <lane id="eb_exit_0" index="0" allow="pedestrian" speed="13.89" length="97.00" width="2.00" shape="43.00,-2.75 140.00,-2.75"/>
        <lane id="eb_exit_1" index="1" disallow="pedestrian" speed="13.89" length="97.00" width="3.50" shape="43.00,0.00 140.00,0.00"/>
        <lane id="eb_exit_2" index="2" disallow="pedestrian" speed="13.89" length="97.00" width="3.50" shape="43.00,3.50 140.00,3.50">
            <neigh lane="wb_approach_2"/>
        </lane>
    </edge>
    <edge id="wb_approach" from="east" to="xwalk" priority="-1">
        <lane id="wb_approach_0" index="0" allow="pedestrian" speed="13.89" length="97.00" width="2.00" shape="140.00,13.25 43.00,13.25"/>
        <lane id="wb_approach_1" index="1" disallow="pedestrian" speed="13.89" length="97.00" width="3.50" shape="140.00,10.50 43.00,10.50"/>
        <lane id="wb_approach_2" index="2" disallow="pedestrian" speed="13.89" length="97.00" width="3.50" shape="140.00,7.00 43.00,7.00">
            <neigh lane="eb_exit_2"/>
        </lane>
    </edge>
    <edge id="wb_exit" from="xwalk" to="west" priority="-1">
        <lane id="wb_exit_0" index="0" allow="pedestrian" speed="13.89" length="200.00" width="2.00" shape="40.00,13.25 -160.00,13.25"/>
        <lane id="wb_exit_1" index="1" disallow="pedestrian" speed="13.89" length="200.00" width="3.50" shape="40.00,10.50 -160.00,10.50"/>
        <lane id="wb_exit_2" index="2" disallow="pedestrian" speed="13.89" length="200.00" width="3.50" shape="40.00,7.00 -160.00,7.00">
            <neigh lane="eb_approach_2"/>
        </lane>
    </edge>

    <junction id="east" type="dead_end" x="140.00" y="5.25" incLanes="eb_exit_0 eb_exit_1 eb_exit_2" intLanes="" shape="140.00,5.25 140.00,-3.75 140.00,5.25"/>
    <junction id="west" type="dead_end" x="-160.00" y="5.25" incLanes="wb_exit_0 wb_exit_1 wb_exit_2" intLanes="" shape="-160.00,5.25 -160.00,14.25 -160.00,5.25"/>
    <junction id="xwalk" type="priority" x="41.50" y="5.25" incLanes="wb_approach_0 wb_approach_1 wb_approach_2 eb_approach_0 eb_approach_1 eb_approach_2 :xwalk_w0_0" intLanes=":xwalk_0_0 :xwalk_0_1 :xwalk_2_0 :xwalk_2_1 :xwalk_c0_0" shape="43.00,14.25 43.00,-3.75 40.00,-3.75 40.00,14.25">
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
