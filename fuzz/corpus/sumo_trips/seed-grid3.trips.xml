<?xml version="1.0" encoding="UTF-8"?>
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="car" accel="2.6"/>
    <trip id="0" depart="0.00" fromJunction="r0c0" toJunction="r1c2"/>
    <trip id="1" depart="2.00" fromJunction="r1c1" toJunction="r0c0"/>
    <trip id="2" depart="2.00" fromJunction="r0c2" toJunction="r1c0"/>
</routes>
