<?xml version="1.0" encoding="UTF-8"?>
<!-- An explicit prioritised 3.0 m marked crossing over all four lanes, without signals: cars yield to persons on it. -->
<connections>
    <crossing node="xwalk" edges="eb_approach wb_exit" priority="true" width="3.0"/>
</connections>
