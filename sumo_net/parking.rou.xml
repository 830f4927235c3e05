<?xml version="1.0" encoding="UTF-8"?>
<!-- Only for viewing the street in sumo-gui (sumo-gui -c sumo_net/parking.sumocfg): parked vehicles in both parking
     lanes before the crosswalk and Poisson flows of pedestrians crossing from both sidewalks. The co-simulation
     does not read this file; its scenarios place the parked rows through libsumo. -->
<routes>
    <route id="eb_park" edges="eb_approach"/>
    <route id="wb_park" edges="wb_exit"/>
    <vehicle id="parked" type="parked" route="eb_park" depart="0" departLane="1" departPos="68.5" departSpeed="0">
        <stop lane="eb_approach_1" endPos="68.5" duration="100000" parking="false"/>
    </vehicle>
    <vehicle id="row_right.0" type="parked_van" route="eb_park" depart="0" departLane="1" departPos="61.0" departSpeed="0">
        <stop lane="eb_approach_1" endPos="61.0" duration="100000" parking="false"/>
    </vehicle>
    <vehicle id="row_left.0" type="parked_car" route="wb_park" depart="0" departLane="1" departPos="11.0" departSpeed="0">
        <stop lane="wb_exit_1" endPos="11.0" duration="100000" parking="false"/>
    </vehicle>
    <personFlow id="from_right" type="ped" begin="0" end="120" period="exp(0.05)" departPos="50">
        <walk from="eb_approach" to="wb_exit" arrivalPos="5"/>
    </personFlow>
    <personFlow id="from_left" type="ped" begin="0" end="120" period="exp(0.05)" departPos="5">
        <walk from="wb_exit" to="eb_approach" arrivalPos="50"/>
    </personFlow>
</routes>
