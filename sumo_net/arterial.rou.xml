<?xml version="1.0" encoding="UTF-8"?>
<!-- Only for viewing the arterial in sumo-gui (sumo-gui -c sumo_net/arterial.sumocfg): traffic in all four lanes,
     which yields at the marked crossing, and Poisson flows of pedestrians crossing from both sidewalks. The
     co-simulation does not read this file; it loads scenarios through libsumo. -->
<routes>
    <flow id="eb" type="car" begin="0" end="120" period="exp(0.2)" from="eb_approach" to="eb_exit" departLane="random" departSpeed="max"/>
    <flow id="wb" type="car" begin="0" end="120" period="exp(0.2)" from="wb_approach" to="wb_exit" departLane="random" departSpeed="max"/>
    <personFlow id="from_right" type="ped" begin="0" end="120" period="exp(0.05)" departPos="60">
        <walk from="eb_approach" to="wb_exit" arrivalPos="5"/>
    </personFlow>
    <personFlow id="from_left" type="ped" begin="0" end="120" period="exp(0.05)" departPos="5">
        <walk from="wb_exit" to="eb_approach" arrivalPos="60"/>
    </personFlow>
</routes>
